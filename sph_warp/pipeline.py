"""What a scene runs: the compile-time switches of its kernels and the ordered list of stages, in one place.

`Pipeline.from_case(case)` reads the case and decides which formulations and terms exist; the kernel factories
(kernels/core.py, kernels/formulations/) compile only those. `describe()` is what `sph-warp run` logs, so a user
sees what is (and is not) being computed.
"""

import dataclasses
import hashlib

import numpy as np

import warp as wp

from .neighbours import ROWS_MAX_PARTICLES, ROWS_MEMORY_SHARE
from .kernels import materials as KM

__all__ = ["Pipeline", "UPDATED", "TOTAL", "FORMULATIONS", "material_fails"]

UPDATED = "updated_lagrangian"
TOTAL = "total_lagrangian"
FORMULATIONS = (UPDATED, TOTAL)
BALSARA = "Balsara switch f = |div v| / (|div v| + |curl v| + 1e-4 c/h)"  # the stage text of the viscosity factor


def _lattice_pairs(case, reach):
    """Neighbours of a point of the case's lattice within `reach` spacings: the sphere's (disc's) volume in
    spacings."""
    import math

    return 4.0 / 3.0 * math.pi * reach**3 if case.dim == 3 else math.pi * reach**2


# device memory a particle takes besides the Verlet list's rows [B] (the bench's count with the grid: 204 in f32,
# 232 at the 5e7-particle head model's peak), and a total-Lagrangian particle besides its stored pairs (391 with
# the grid source), each doubled in f64, for the choice of the pairs' sources below
REST_BYTES = 250
TL_REST_BYTES = 400


def _value_bytes(case, precision):
    """Bytes a value of the case's precision takes, over those of f32 (1 or 2)."""
    return 2 if (precision or case.simulation.get("precision")) == "f64" else 1


def _stored_pairs(case):
    """The total-Lagrangian particles of the case, the reference pairs of a lattice's inner particle within 2h, and
    the bytes of their stored rows (4 a pair, rows as wide as the longest: those pairs with 10 % to spare)."""
    n = sum(len(b["points"]) for b in case.bodies if b["formulation"] == TOTAL)
    per = _lattice_pairs(case, 2.0 * case.simulation["smoothing_ratio"])
    return n, per, 4 * 1.1 * n * per


def _rows_unfit(n, need, free_bytes):
    """Why pair rows (sph_warp.neighbours.rows_fit) for n particles, in a model of `need` bytes [B] in all, cannot
    be held, or None where they can: past ROWS_MAX_PARTICLES, or past ROWS_MEMORY_SHARE of the device's free
    memory `free_bytes` [B] (None: not checked)."""
    if n > ROWS_MAX_PARTICLES:
        return f"past the {ROWS_MAX_PARTICLES:.3g} particles its rows reach"
    if free_bytes is not None and need > ROWS_MEMORY_SHARE * free_bytes:
        return f"{need / 1e9:.1f} GB with the rest of the model, more than the device's {free_bytes / 1e9:.1f} GB free"
    return None


def _list_fits(case, free_bytes=None, precision=None, tl_pairs=None):
    """Whether the Verlet list of the case can be held: its rows (a row for every particle of the scene, as wide as
    sph_warp.neighbours.VerletList makes it, 4 B a pair) reach every particle and, where the device's free memory
    `free_bytes` [B] is given, fit in it with the rest of the model (REST_BYTES a particle, and the
    total-Lagrangian bodies' stored pairs where tl_pairs is "stored"): `_rows_unfit`. If not, the case runs with
    the grid and says so (a model whose other arrays outgrow the estimate stops at its start with a message naming
    simulation.neighbours). The widest row: the pairs of a lattice within (1 + neighbour_skin) 2h, with 10 % to
    spare (a lattice point's count exceeds the sphere's volume by up to 4 % at h / dx 1.2-2)."""
    import math
    import warnings

    from .neighbours import VerletList

    sim = case.simulation
    n = sum(len(b["points"]) for b in case.bodies)
    per = _lattice_pairs(case, 2.0 * sim["smoothing_ratio"] * (1.0 + sim["neighbour_skin"]))
    rows = 4 * n * (math.ceil(VerletList.HEADROOM * 1.1 * per) + VerletList.SLACK)
    rest = REST_BYTES * n * _value_bytes(case, precision)
    if tl_pairs == "stored":
        rest += _stored_pairs(case)[2]
    why = _rows_unfit(n, rows + rest, free_bytes)
    if why is None:
        return True
    warnings.warn(f"{case.path}: simulation.neighbours = \"list\" would store about {n * per:.3g} pairs for "
                  f"{n} particles ({rows / 1e9:.1f} GB), {why}: this case runs with the grid instead")
    return False


def _tl_pairs(case, tl, free_bytes=None, precision=None):
    """total_lagrangian.pairs of the case: a stored list ("stored", the default) only where its rows
    (`_stored_pairs`) reach every particle and, where the device's free memory `free_bytes` [B] is given, fit in
    it with the rest of the model (TL_REST_BYTES a particle): `_rows_unfit`; else the reference cells swept in each
    pass ("grid": the same sums, no list), which the case is told."""
    import warnings

    want = tl.get("pairs", "stored")
    if want != "stored":
        return want
    n, per, rows = _stored_pairs(case)
    why = _rows_unfit(n, rows + TL_REST_BYTES * n * _value_bytes(case, precision), free_bytes)
    if why is None:
        return want
    warnings.warn(f"{case.path}: total_lagrangian.pairs = \"stored\" would hold about {n * per:.3g} reference "
                  f"pairs for {n} particles ({rows / 1e9:.1f} GB), {why}: this case sweeps the reference cells "
                  f"instead (pairs = \"grid\")")
    return "grid"


def material_fails(m):
    """Whether a validated material can fail (damage stage compiled in): Johnson-Cook failure or spall = "fail"."""
    return m.get("johnson_cook_failure") is not None or m.get("spall") == "fail"


@dataclasses.dataclass(frozen=True)
class Pipeline:
    """Compile-time configuration of the SPH kernels of one scene."""

    dim: int
    precision: str  # "f32" | "f64"
    kernel: str
    density: str  # "continuity" | "summation" (updated-Lagrangian bodies)
    eos_kinds: tuple  # EOS codes used by the scene's materials
    plasticity: bool  # some material has a yield stress
    viscosity: bool  # artificial viscosity alpha or beta > 0
    gravity: bool  # non-zero gravity
    walls: bool  # at least one wall
    friction: bool  # some wall has friction
    constraints: bool  # at least one prescribed-velocity region
    damping: bool = False  # [damping]: mass-proportional damping in the integration
    artificial_stress: bool = False  # [artificial_stress] present
    density_diffusion: bool = False  # [density_diffusion] present
    gradient_correction: str = "none"  # "none" | "shepard" | "kernel_gradient" | "mls"
    sph_form: str = "mass"  # "mass" (Lu et al. eqs 9, 23) | "volume" (volume-weighted sums)
    split_stress: bool = False  # constitutive update in its own pass after the strain-rate gather (performance)
    formulations: tuple = (UPDATED,)  # the formulations of the scene's bodies
    elasticity_kinds: tuple = (KM.ELASTICITY_CODES["hypoelastic"],)  # of total-Lagrangian materials
    hourglass: bool = False  # total-Lagrangian hourglass control (coefficient > 0)
    reference_update: bool = False  # total-Lagrangian reference configuration updated on a pair-stretch threshold
    tl_pairs: str = "stored"  # total-Lagrangian pairs: "stored" (a list) | "grid" (the reference cells swept)
    tl_sweep: int = 2  # cells of the total-Lagrangian reference cell list per support radius (performance knob)
    contact: bool = False  # bodies in more than one bond group: the contact stage between them, and the SPH sums
    #                        skip pairs of different groups
    contact_friction: bool = False  # [contact] friction > 0
    boundary_repulsion: bool = False  # [boundary_repulsion]: fluid particles pushed off fixed bodies' particles
    shifting: bool = False  # [particle_shifting]: fluid particles shifted down the concentration gradient
    rigid: bool = False  # some body is rigid
    johnson_cook: bool = False  # some material has a Johnson-Cook flow stress
    failure: bool = False  # some material has a Johnson-Cook failure strain or spall = "fail" (damage)
    av_switch: bool = False  # artificial_viscosity.switch = "balsara"
    neighbour_list: bool = False  # simulation.neighbours = "list": updated-Lagrangian pairs from a Verlet list
    list_cells: int = 1  # the list's build cells per grid cell (2h) along an axis, 1, 2 (cells of h) or 4 (knob)
    packed_gather: int = 2  # the pair passes read a neighbour's values packed: 2 in columns, 1 in records, 0 not
    prefetch_pairs: int = 1  # pair loops load the next pair's index (1) or index and position (2) early (knob)
    block_dim: int = 0  # threads a block of the updated-Lagrangian pair passes on CUDA, 0 for Warp's 256 (knob)
    max_registers: int = 0  # register cap of the pair passes on CUDA, 0 for each formulation's default (performance knob)

    @property
    def real(self):
        return wp.float64 if self.precision == "f64" else wp.float32

    @property
    def has_updated(self):
        return UPDATED in self.formulations

    @property
    def has_total(self):
        return TOTAL in self.formulations

    @property
    def contact_stage(self):
        """The stage of kernels/contact.py runs: contact between bond groups, the boundary repulsion, or both."""
        return self.contact or self.boundary_repulsion

    @property
    def mixed(self):
        """More than one kind of particle (updated-, total-Lagrangian, rigid) in one scene: each stage skips the
        particles of the others."""
        return len(self.formulations) + int(self.rigid) > 1

    @property
    def needs_v_pred(self):
        """The artificial stress books its work with velocities predicted at the time of the forces."""
        return self.has_updated and self.artificial_stress

    @property
    def separate_heat(self):
        """The internal energy takes more than the viscous heating (the artificial stress's work): the force stages
        write it to an array of its own."""
        return self.needs_v_pred

    @property
    def hourglass_energy(self):
        """Total-Lagrangian hourglass control: its energy is a potential of its own (an /energy column)."""
        return self.has_total and self.hourglass

    @property
    def energy_rates(self):
        """Some pair term heats the material (viscosity, artificial stress, hourglass control): integrate adds it."""
        return self.viscosity or self.separate_heat

    @property
    def module(self):
        """Warp module name: one compiled module per distinct configuration."""
        key = repr(dataclasses.astuple(self)).encode()
        return "sph_warp_solid_" + hashlib.sha1(key).hexdigest()[:12]

    @classmethod
    def from_case(cls, case, precision=None, free_bytes=None):
        """The pipeline of a validated case (precision: 'f32' | 'f64' to override the case's). free_bytes: the
        device's free memory [B], which the Verlet list must fit with the rest of the model (`_list_fits`); None
        (the CPU, or a description without a device) checks only the particles its rows reach."""
        names = list(case.materials)
        used = {names[k] for b in case.bodies for k in np.unique(b["material_ids"])}
        mats = [case.materials[n] for n in used]
        total_mats = {names[k] for b in case.bodies if b["formulation"] == TOTAL for k in np.unique(b["material_ids"])}
        av = case.artificial_viscosity
        sim = case.simulation
        tl = case.total_lagrangian
        forms = tuple(f for f in FORMULATIONS if any(b["formulation"] == f for b in case.bodies))
        contact = len({b.get("_group", 0) for b in case.bodies}) > 1
        tl_pairs = _tl_pairs(case, tl, free_bytes, precision) if TOTAL in forms else tl.get("pairs", "stored")
        neighbour_list = UPDATED in forms and sim["neighbours"] == "list" and _list_fits(
            case, free_bytes, precision, tl_pairs if TOTAL in forms else None)
        return cls(
            dim=case.dim,
            precision=precision or sim["precision"],
            kernel=sim["kernel"],
            density=sim["density"],
            eos_kinds=tuple(sorted({KM.EOS_CODES[m["eos"]["type"]] for m in mats})),
            plasticity=any(m["yield_stress"] is not None or m.get("johnson_cook") is not None for m in mats),
            viscosity=av["alpha"] > 0.0 or av["beta"] > 0.0,
            gravity=any(g != 0.0 for g in sim["gravity"]),
            walls=len(case.walls) > 0,
            friction=any(w["friction"] > 0.0 for w in case.walls),
            constraints=len(case.constraints) > 0,
            damping=case.damping is not None,
            artificial_stress=case.artificial_stress is not None,
            density_diffusion=case.density_diffusion is not None,
            gradient_correction=sim["gradient_correction"],
            sph_form=sim["sph_form"],
            formulations=forms,
            elasticity_kinds=tuple(sorted({KM.ELASTICITY_CODES[case.materials[n]["elasticity"]] for n in total_mats}))
            or (KM.ELASTICITY_CODES["hypoelastic"],),
            hourglass=TOTAL in forms and tl["hourglass"] > 0.0,
            reference_update=TOTAL in forms and tl["reference_update_stretch"] is not None,
            tl_pairs=tl_pairs,
            contact=contact,
            contact_friction=contact and case.contact["friction"] > 0.0,
            boundary_repulsion=case.boundary_repulsion is not None,
            shifting=case.particle_shifting is not None,
            rigid=any(b["rigid"] for b in case.bodies),
            johnson_cook=any(m.get("johnson_cook") is not None for m in mats),
            failure=any(material_fails(m) for m in mats),
            av_switch=(av["alpha"] > 0.0 or av["beta"] > 0.0) and av.get("switch", "none") == "balsara",
            neighbour_list=neighbour_list,
        )

    def _eos(self):
        return "+".join(k for k, c in KM.EOS_CODES.items() if c in self.eos_kinds)

    def stages(self):
        """The stages of one step, in order, with the terms each one compiles."""
        terms_c = ["leap-frog (eqs 10-11)"]
        if self.gravity:
            terms_c.append("gravity")
        if self.walls:
            terms_c.append("walls" + (" with friction" if self.friction else ""))
        if self.constraints:
            terms_c.append("prescribed velocities")
        if self.damping:
            terms_c.append("mass-proportional damping")
        if self.shifting:
            terms_c.append("particle shifting of the fluid (D = A h |v| dt)")
        if self.rigid:
            terms_c.append("rigid bodies (force and torque of their particles)")
        out = [("time step", ["CFL + force criterion, on the device"]), ("integrate", terms_c)]
        if self.has_updated:
            prefix = "updated-Lagrangian " if self.mixed else ""
            grad = ("velocity gradient (eq 9)" if self.sph_form == "mass" else "velocity gradient, volume-weighted") \
                if self.gradient_correction == "none" else f"velocity gradient, {self.gradient_correction} corrected"
            terms_a = [grad, f"density: {self.density}", "Jaumann/Hooke", f"EOS: {self._eos()}"]
            if self.density_diffusion:
                terms_a.append("delta-SPH density diffusion")
            if self.plasticity:
                terms_a.append("J2 radial return" + (" (Johnson-Cook)" if self.johnson_cook else "")
                               + (", damage" if self.failure else ""))
            elif self.failure:
                terms_a.append("damage (spall)")
            if self.artificial_stress:
                terms_a.append("artificial stress tensor")
            if self.av_switch:
                terms_a.append(BALSARA)
            terms_b = [("stress divergence (eq 23)" if self.sph_form == "mass" else
                        "stress divergence, volume form (sigma_i + sigma_j)/(rho_i rho_j)")
                       + (f", {self.gradient_correction} corrected"
                          if self.gradient_correction in ("shepard", "kernel_gradient") else "")]
            if self.viscosity:
                terms_b.append("artificial viscosity (eqs 19-22)" + (", Balsara switch" if self.av_switch else ""))
            if self.artificial_stress:
                terms_b.append("artificial stress (Gray-Monaghan-Swift 2001)")
            out += [("neighbour grid", ["wp.HashGrid, cell = 2h"]
                     + (["Verlet list with a skin, rebuilt when a particle moved half the skin"]
                        if self.neighbour_list else [])),
                    (prefix + "strain rate and stress", terms_a), (prefix + "momentum", terms_b)]
        if self.has_total:
            kinds = [k for k, c in KM.ELASTICITY_CODES.items() if c in self.elasticity_kinds]
            terms_a = ["deformation gradient from the reference " + ("pair list" if self.tl_pairs == "stored" else
                                                                     "cell list") + ", corrected gradients",
                       "stress: " + "+".join(kinds)]
            if KM.ELASTICITY_CODES["hypoelastic"] in self.elasticity_kinds:
                terms_a.append(f"EOS: {self._eos()}, corotated Hooke rate" + (" + J2 radial return"
                                                                           if self.plasticity else ""))
            terms_b = ["first Piola-Kirchhoff divergence"]
            if self.hourglass:
                terms_b.append("hourglass control (Ganzenmueller 2015)")
            if self.av_switch:
                terms_a.append(BALSARA)
            if self.viscosity:
                terms_b.append("artificial viscosity" + (", Balsara switch" if self.av_switch else ""))
            if self.reference_update:
                terms_b.append("reference update on pair stretch")
            out += [("total-Lagrangian deformation and stress", terms_a), ("total-Lagrangian momentum", terms_b)]
        if self.contact:
            out += [("contact between bodies", ["penalty on particle pairs of different bodies"]
                     + (["Coulomb friction"] if self.contact_friction else []))]
        if self.boundary_repulsion:
            out += [("boundary repulsion", ["penalty pushing fluid particles off fixed bodies' particles"])]
        if self.shifting:
            out += [("particle shifting", ["concentration gradient with the anti-clumping term (Lind et al. 2012)",
                                           "normal part removed at the free surface"])]
        return out

    def describe(self):
        lines = [f"{self.dim}D, {self.precision}, kernel {self.kernel}, " + " + ".join(self.formulations)]
        for name, terms in self.stages():
            lines.append(f"  {name}: {', '.join(terms)}")
        return "\n".join(lines)
