"""Case files: TOML in SI units, validated completely before anything runs or is written.

`load_case(path)` reads and validates a file; `parse_case(text, path)` a string. Any missing, mistyped,
unknown or non-physical value raises CaseError naming the file and the dotted key. The schema below is the
single source of the key reference in docs/guide/case-keys.md (`sph-warp keys`).
"""

import dataclasses
import math
import os
import tomllib
import warnings

import numpy as np

from .errors import CaseError
from .pipeline import FORMULATIONS, TOTAL, UPDATED
from .schema import REQUIRED, ArrayOf, Bool, Choice, Ctx, DictOf, Num, Table, Tagged, Text, TextList, Vec, markdown
from .shapes import REGION_SCHEMA, SHAPE_SCHEMA, lattice_points, make_shape, shell_points

__all__ = ["Case", "load_case", "parse_case", "CASE_SCHEMA", "key_reference"]

KERNELS = ("cubic_spline", "wendland_c2", "quartic")


def _derived(doc):
    def f():
        return None

    f.doc = doc
    return f


def _derived_value(doc, make):
    make.doc = doc
    return make


def _sim_check(out, key, ctx):
    lo, hi = out["density_ratio_range"]
    if not (0.0 < lo < 1.0 < hi):
        ctx.fail(f"{key}.density_ratio_range", f"must satisfy 0 < min < 1 < max, got [{lo}, {hi}]")
    if out["time_step"] is not None and out["time_step"] > out["end_time"]:
        ctx.fail(f"{key}.time_step", f"must not exceed end_time = {out['end_time']} s")


def _domain_check(out, key, ctx):
    for k in range(ctx.dim):
        if not out["max"][k] > out["min"][k]:
            ctx.fail(f"{key}.max[{k}]", f"must be greater than min[{k}]")


SIMULATION = Table(
    {
        "name": (Text("case name used for output files (default: the file's stem)"), None),
        "dimension": (Num("2 (plane strain) or 3", integer=True, choices=(2, 3)), REQUIRED),
        "end_time": (Num("simulated time to reach", "s", gt=0.0), REQUIRED),
        "output_interval": (Num("time between frames written to the HDF5 file", "s", gt=0.0), _derived("end_time / 10")),
        "energy_interval": (Num("time between rows of /energy", "s", gt=0.0), _derived("output_interval / 10")),
        "cfl": (Num("Courant number on (c + abs(v)) over h", gt=0.0, le=1.5), 0.3),
        "force_cfl": (Num("factor of the force criterion dt <= f sqrt(h / abs(a))", gt=0.0, le=1.5), 0.25),
        "time_step": (Num("fixed time step; overrides the adaptive choice", "s", gt=0.0), None),
        "max_time_step": (Num("upper bound of the adaptive time step", "s", gt=0.0), None),
        "dt_growth": (Num("largest ratio between two consecutive time steps", ge=1.0, le=2.0), 1.1),
        "precision": (Choice(("f32", "f64"), "floating-point precision of the whole state"), "f32"),
        "kernel": (Choice(KERNELS, "smoothing kernel"), "cubic_spline"),
        "smoothing_ratio": (Num("smoothing length over particle spacing, h / dx (support radius 2h)", ge=0.8, le=3.0), 1.3),
        "density": (Choice(("continuity", "summation"), "density by the continuity equation or by summation, Lu et al. eq (12)"), "continuity"),
        "gradient_correction": (Choice(("none", "shepard", "kernel_gradient", "mls"),
                                       "correction of the kernel gradient: Shepard, Randles-Libersky kernel-gradient matrix, "
                                       "or first-order moving least squares (velocity gradient only)"), "none"),
        "sph_form": (Choice(("mass", "volume"),
                            "weights of the SPH sums: mass (Lu et al. eqs 9 and 23: sum m_j .../rho_i, sigma/rho^2 pairs) or "
                            "volume (sum V_j ..., (sigma_i + sigma_j)/(rho_i rho_j) pairs: no spurious force at a "
                            "density jump under uniform stress)"), "mass"),
        "particle_order": (Choice(("input", "cells"),
                                  "how particles are stored on the device: as the bodies generate them (input) or, "
                                  "within each body, sorted by neighbour-grid cell (cells: a cell's particles are "
                                  "contiguous in memory, as the neighbour sums visit them: 11-16 % faster on an H200); "
                                  "output keeps the input order either way; a restart needs the order its checkpoint "
                                  "was written with"), "cells"),
        "neighbours": (Choice(("grid", "list"),
                              "where the updated-Lagrangian sums find their pairs: the hash grid's candidates each "
                              "step (grid), or a Verlet list of the pairs within (1 + neighbour_skin) x 2h, rebuilt "
                              "on the device only when a particle has moved half the skin (list: fewer candidates "
                              "a step, about 500 B a particle more device memory in 3D); results agree to "
                              "round-off; where the list would not fit the device's free memory the run takes the "
                              "grid by itself"),
                       "list"),
        "neighbour_skin": (Num("skin of the Verlet list as a fraction of the support radius 2h (neighbours = "
                               "\"list\"): a larger skin rebuilds less often and stores more pairs", ge=0.0, le=1.0),
                           0.1),
        "gravity": (Vec("gravitational acceleration", "m/s^2"), _derived("zero")),
        "domain": (
            Table({"min": (Vec("lower corner", "m"), REQUIRED), "max": (Vec("upper corner", "m"), REQUIRED)}, check=_domain_check,
                  doc="box that particles must stay in (default: the particles' box grown on every side by its size plus "
                      "3 x the fastest initial speed x end_time)"),
            None,
        ),
        "density_ratio_range": (Vec("watchdog: allowed range of rho / rho0", length=2, gt=0.0), [0.2, 5.0]),
        "dt_collapse": (Num("watchdog: stop when dt falls below this fraction of the first step", gt=0.0, lt=1.0), 1.0e-4),
        "energy_growth_limit": (Num("watchdog: stop when the total energy exceeds its start plus the work done on "
                                    "the bodies (clamps, driven walls) by more than this fraction of the energy in "
                                    "play", gt=0.0), 0.05),
    },
    check=_sim_check,
    doc="run control",
)

VISCOSITY = Table(
    {
        "alpha": (Num("linear coefficient of Monaghan's viscosity, Lu et al. eq (19)", ge=0.0), 1.0),
        "beta": (Num("quadratic coefficient, Lu et al. eq (19)", ge=0.0), 1.0),
        "epsilon": (Num("singularity guard eps of Lu et al. eq (20)", gt=0.0), 0.01),
        "switch": (Choice(("none", "balsara"),
                          "\"balsara\" scales each pair's term by (f_i + f_j) / 2, f = |div v| / (|div v| + |curl v| + "
                          "1e-4 c / h) (Balsara 1995): full strength in compression, almost none in shear flow, whose "
                          "artificial viscosity (about alpha c h / 10 [m^2/s]) would otherwise set the drag"),
                   "none"),
    },
    doc="artificial viscosity (defaults apply when the table is absent)",
)

ARTIFICIAL_STRESS = Table(
    {
        "epsilon": (Num("strength eps of the artificial stress, R = -eps sigma / rho^2 in tension", gt=0.0, le=1.0), 0.3),
        "exponent": (Num("exponent n of f_ij = W(r_ij) / W(dx)", gt=0.0, le=12.0), 4.0),
    },
    doc="Monaghan (2000) / Gray, Monaghan & Swift (2001) artificial stress against the tensile instability; on when present",
)

TOTAL_LAGRANGIAN = Table(
    {
        "hourglass": (Num("coefficient alpha of the hourglass control, an energy alpha/2 E V_i V_j W/R^2 |F_i X_ij - "
                          "x_ij|^2 per pair after Ganzenmueller (2015) (0: off; 3 from the bending study in "
                          "docs/studies/total_lagrangian)", ge=0.0, le=100.0), 3.0),
        "reference_update_stretch": (Num("make the current configuration the reference when a pair is stretched by "
                                         "more than this fraction of its reference length (large plastic flow); "
                                         "omit to keep the initial reference", gt=0.0), None),
        "pairs": (Choice(("stored", "grid"), "where each step takes the reference neighbours from: stored (a pair "
                         "list, 4 bytes a pair: about 290 bytes a particle in 3D) or grid (the reference cell list "
                         "swept in every pass: about 8 bytes a particle, more candidates per pass, 2.7x slower on an "
                         "H200); the results are identical; where the stored pairs would not fit the device's "
                         "free memory the run takes grid by itself"), "stored"),
    },
    doc="settings of the total-Lagrangian bodies (bodies[].formulation = \"total_lagrangian\")",
)

CONTACT = Table(
    {
        "stiffness": (Num("penalty stiffness factor kappa of the contact between particles of different bodies (a "
                          "pair's contact period is 2 pi h / (c sqrt(kappa)), c the stiffer material's wave speed; at 1, "
                          "as for walls, particles of a disordered body pressed at v/c = 0.09 slip between those of a "
                          "lattice body, at 4 they do not)", gt=0.0, le=100.0), 4.0),
        "distance": (Num("particles of different bodies touch when closer than this many particle spacings "
                         "(1: the lattice spacing, the bodies' surfaces half a spacing outside their particles)",
                         gt=0.0, le=2.0), 1.0),
        "friction": (Num("Coulomb friction coefficient between bodies", ge=0.0, le=10.0), 0.0),
    },
    doc="contact between bodies that are not bonded: a penalty force on particle pairs closer than the contact "
        "distance, which stops interpenetration without sticking (the bodies' SPH sums stay apart)",
)

PARTICLE_SHIFTING = Table(
    {
        "coefficient": (Num("A of the shifting's diffusion coefficient D = A h |v| dt (Skillen et al. 2013, who "
                            "recommend 2 within 1-6): how fast crowded fluid particles spread out", gt=0.0, le=6.0),
                        2.0),
        "anti_clumping": (Num("R of the anti-clumping term 1 + R (W_ij / W(dx))^4 in the concentration gradient "
                              "(Lind et al. 2012): pairs closer than the spacing push apart harder", ge=0.0, le=1.0),
                          0.2),
        "surface_divergence": (Num("a fluid particle whose divergence of position div r = -sum_j V_j x_ij . "
                                   "grad_i W_ij (about 2 inside a 2D fluid, 3 in 3D) is below this lies at a free "
                                   "surface and is shifted only along it (default: 1.5 in 2D, 2.75 in 3D: the "
                                   "outermost layer of particles; at most the dimension less 0.2, above which "
                                   "particles inside the fluid would count as surface)", gt=0.0, le=2.8), None),
    },
    doc="particle shifting of the fluid bodies (materials of shear modulus 0 in free updated-Lagrangian bodies): "
        "each particle also moves down the gradient of the particle concentration, which keeps the particles "
        "evenly spread where the flow stretches them into lines (Lind et al. 2012's Fickian shifting; no other "
        "field is corrected for the move); solids and fixed, rigid or clamped particles are not shifted (on when "
        "present)",
)


BOUNDARY_REPULSION = Table(
    {
        "stiffness": (Num("penalty stiffness factor kappa of the push (the [contact] law: k = kappa mu (c / h)^2); "
                          "at 1 a particle arriving at v / c = 0.1 stops 0.18 spacings inside the distance "
                          "(measured: a 2D water blob thrown at a wall at v / c = 0.4 stays 0.16 spacings outside the "
                          "wall's face, where without it a particle crossed the three layers)",
                          gt=0.0, le=100.0), 1.0),
        "distance": (Num("a fluid particle is pushed when closer than this many spacings to a fixed body's particle "
                         "(0.9: water resting on a wall, one spacing from its first layer, feels nothing, and the gap "
                         "between four wall particles, 0.71 spacings from each, is closed)", gt=0.5, le=1.5), 0.9),
    },
    doc="a repulsive force between fluid particles (shear modulus 0, free) and the particles of fixed bodies they "
        "are bonded to, beside the dynamic boundary's pressure: it stops a particle that reaches a wall with no "
        "pressure to push it back (the corners of a tank) (on when present)",
)

DAMPING = Table(
    {
        "coefficient": (Num("mass-proportional damping coefficient zeta: every free particle feels -zeta v "
                            "(about twice the lowest angular frequency of the structure damps it critically; the "
                            "time step is kept below 1 / zeta)",
                            "1/s", gt=0.0), REQUIRED),
        "until": (Num("the damping acts on the steps that end before this time (a preload settled before the "
                      "event); omit to damp the whole run", "s", gt=0.0), None),
    },
    doc="mass-proportional damping (dynamic relaxation): brings a body under a steady load to rest at its static "
        "state; the energy it removes is reported as damping_work; on when present",
)

DENSITY_DIFFUSION = Table(
    {"delta": (Num("coefficient of the delta-SPH density diffusion term (Molteni & Colagrossi 2009)", gt=0.0, le=1.0), 0.1)},
    doc="delta-SPH density diffusion, damps pressure noise in near-incompressible materials; on when present",
)

EOS = Tagged(
    {
        "linear": Table({"bulk_modulus": (Num("bulk modulus K", "Pa", gt=0.0), None)}),
        "tait": Table(
            {
                "sound_speed": (Num("reference sound speed c0", "m/s", gt=0.0), REQUIRED),
                "gamma": (Num("exponent", gt=0.0), 7.0),
            }
        ),
        "mie_gruneisen": Table(
            {
                "c0": (Num("bulk sound speed (Hugoniot intercept)", "m/s", gt=0.0), REQUIRED),
                "s": (Num("Hugoniot slope dUs/dup", ge=0.0), REQUIRED),
                "gamma0": (Num("Grueneisen parameter", ge=0.0), REQUIRED),
            }
        ),
    },
    doc="equation of state",
)


def _material_check(out, key, ctx):
    has_g = out["shear_modulus"] is not None
    has_e = out["youngs_modulus"] is not None
    has_nu = out["poisson_ratio"] is not None
    if has_e != has_nu:
        missing = "poisson_ratio" if has_e else "youngs_modulus"
        ctx.fail(f"{key}.{missing}", "missing: youngs_modulus and poisson_ratio are given together")
    if has_g and has_e:
        ctx.fail(f"{key}.youngs_modulus", "give either shear_modulus or youngs_modulus + poisson_ratio, not both")
    if not has_g and not has_e:
        ctx.fail(f"{key}.shear_modulus", "missing required key (or give youngs_modulus and poisson_ratio); use 0 for a fluid")
    eos = out["eos"]
    if has_e:
        E, nu = out["youngs_modulus"], out["poisson_ratio"]
        if not (-1.0 < nu < 0.5):
            ctx.fail(f"{key}.poisson_ratio", f"must lie in (-1, 0.5), got {nu}")
        out["shear_modulus"] = E / (2.0 * (1.0 + nu))
        K = E / (3.0 * (1.0 - 2.0 * nu))
        if eos["type"] == "linear":
            if eos["bulk_modulus"] is not None:
                ctx.fail(f"{key}.eos.bulk_modulus", "is implied by youngs_modulus and poisson_ratio; give one or the other")
            eos["bulk_modulus"] = K
    elif eos["type"] == "linear" and eos["bulk_modulus"] is None:
        ctx.fail(f"{key}.eos.bulk_modulus", "missing required key for a linear EOS")
    G = out["shear_modulus"]
    K = reference_bulk_modulus(out)
    if G > 0.0:
        nu = (3.0 * K - 2.0 * G) / (2.0 * (3.0 * K + G))
        if not (-1.0 < nu < 0.5):
            ctx.fail(f"{key}.shear_modulus", f"gives a Poisson ratio {nu:.4f} outside (-1, 0.5) with K = {K:g} Pa")
    if out["johnson_cook"] is not None:
        for k in ("yield_stress", "hardening_modulus"):
            if out[k] is not None:
                ctx.fail(f"{key}.{k}", "give either johnson_cook or yield_stress / hardening_modulus, not both")
        if G == 0.0:
            ctx.fail(f"{key}.johnson_cook", "a fluid (shear_modulus = 0) cannot yield")
        if out["elasticity"] != "hypoelastic":
            ctx.fail(f"{key}.johnson_cook", f"plasticity is available with elasticity = \"hypoelastic\" only, "
                                            f"not {out['elasticity']}")
    if out["spall"] == "fail" and (out["min_pressure"] is None or out["min_pressure"] >= 0.0):
        ctx.fail(f"{key}.spall", "\"fail\" fails a particle at the pressure cutoff: give a min_pressure below 0 "
                                 "(at a cutoff of 0 every particle at rest would fail)")
    if out["johnson_cook_failure"] is not None and out["johnson_cook"] is None and out["yield_stress"] is None:
        ctx.fail(f"{key}.johnson_cook_failure", "failure counts plastic strain: give johnson_cook or yield_stress")
    if out["hardening_modulus"] is not None and out["yield_stress"] is None:
        ctx.fail(f"{key}.hardening_modulus", "needs yield_stress")
    if out["yield_stress"] is not None and G == 0.0:
        ctx.fail(f"{key}.yield_stress", "a fluid (shear_modulus = 0) cannot yield")
    if out["hardening_modulus"] is None:
        out["hardening_modulus"] = 0.0
    if out["elasticity"] != "hypoelastic":
        if G == 0.0:
            ctx.fail(f"{key}.elasticity", f"{out['elasticity']} needs a shear modulus > 0")
        if out["yield_stress"] is not None:
            ctx.fail(f"{key}.yield_stress", f"plasticity is available with elasticity = \"hypoelastic\" only, "
                                            f"not {out['elasticity']}")
        if out["elasticity"] == "st_venant_kirchhoff" and eos["type"] != "linear":
            ctx.fail(f"{key}.eos.type", "st_venant_kirchhoff takes its bulk modulus from a linear EOS (or from "
                                        f"youngs_modulus and poisson_ratio), got {eos['type']!r}")


def reference_bulk_modulus(mat):
    """Bulk modulus at the reference state [Pa]: K, or rho0 c0^2 for tait and mie_gruneisen."""
    eos = mat["eos"]
    if eos["type"] == "linear":
        return eos["bulk_modulus"]
    c0 = eos["sound_speed"] if eos["type"] == "tait" else eos["c0"]
    return mat["density"] * c0 * c0


def _jc_check(out, key, ctx):
    if (out["melting_temperature"] is None) != (out["specific_heat"] is None):
        missing = "specific_heat" if out["specific_heat"] is None else "melting_temperature"
        ctx.fail(f"{key}.{missing}", "thermal softening needs both melting_temperature and specific_heat")
    if out["melting_temperature"] is not None and out["melting_temperature"] <= out["room_temperature"]:
        ctx.fail(f"{key}.melting_temperature", f"must be above room_temperature ({out['room_temperature']} K)")


JOHNSON_COOK = Table(
    {
        "A": (Num("yield stress at the reference rate and room temperature", "Pa", gt=0.0), REQUIRED),
        "B": (Num("hardening modulus B of B eps_p^n", "Pa", ge=0.0), REQUIRED),
        "n": (Num("hardening exponent", gt=0.0, le=2.0), REQUIRED),
        "C": (Num("strain-rate coefficient of 1 + C ln(rate / reference_strain_rate)", ge=0.0), 0.0),
        "m": (Num("thermal-softening exponent of 1 - T*^m", gt=0.0), 1.0),
        "reference_strain_rate": (Num("reference strain rate", "1/s", gt=0.0), 1.0),
        "room_temperature": (Num("room (reference) temperature", "K", gt=0.0), 293.0),
        "melting_temperature": (Num("melting temperature (omit: no thermal softening)", "K", gt=0.0), None),
        "specific_heat": (Num("specific heat c_v for the adiabatic heating by plastic work", "J/(kg K)", gt=0.0), None),
        "taylor_quinney": (Num("fraction beta of the plastic work that heats the material", ge=0.0, le=1.0), 0.9),
    },
    doc="Johnson & Cook (1983) flow stress sigma_y = (A + B eps_p^n)(1 + C ln(rate*))(1 - T*^m), T from the "
        "plastic work (adiabatic), instead of yield_stress and hardening_modulus",
    check=_jc_check,
)

JOHNSON_COOK_FAILURE = Table(
    {
        "D1": (Num("failure-strain constant D1 of D1 + D2 exp(D3 sigma*)"), REQUIRED),
        "D2": (Num("failure-strain constant D2"), REQUIRED),
        "D3": (Num("failure-strain triaxiality exponent D3 (sigma* = -p / sigma_eq)"), REQUIRED),
        "D4": (Num("failure-strain rate coefficient D4 of 1 + D4 ln(rate*)"), 0.0),
        "D5": (Num("failure-strain temperature coefficient D5 of 1 + D5 T* (needs johnson_cook's temperatures)"), 0.0),
        "reference_strain_rate": (Num("reference strain rate of the rate term", "1/s", gt=0.0), 1.0),
    },
    doc="Johnson & Cook (1985) failure: damage D = sum d eps_p / eps_f; a particle at D >= 1 keeps no shear "
        "stress and no tension (debris); updated_lagrangian bodies",
)


MATERIAL = Table(
    {
        "density": (Num("reference density rho0", "kg/m^3", gt=0.0), REQUIRED),
        "shear_modulus": (Num("shear modulus G (0 for a fluid)", "Pa", ge=0.0), None),
        "youngs_modulus": (Num("Young's modulus E, with poisson_ratio, instead of shear_modulus", "Pa", gt=0.0), None),
        "poisson_ratio": (Num("Poisson's ratio, in (-1, 0.5)"), None),
        "eos": (EOS, _derived_value("linear (K from youngs_modulus, poisson_ratio)", lambda: {"type": "linear", "bulk_modulus": None})),
        "yield_stress": (Num("initial von Mises yield stress Y0; omit for an elastic material", "Pa", gt=0.0), None),
        "hardening_modulus": (Num("linear isotropic plastic hardening modulus H, sigma_y = Y0 + H eps_p", "Pa", ge=0.0), None),
        "johnson_cook": (JOHNSON_COOK, None),
        "johnson_cook_failure": (JOHNSON_COOK_FAILURE, None),
        "min_pressure": (Num("pressure cutoff: p = max(p, min_pressure)", "Pa", le=0.0), None),
        "spall": (Choice(("hold", "fail"),
                         "what min_pressure does: hold the pressure at the cutoff (the material stretches at constant "
                         "tension), or fail a particle whose pressure reaches it (tensile failure: it keeps no shear "
                         "stress and no tension, as Johnson-Cook failure; LS-DYNA's spall model 3); updated_lagrangian "
                         "bodies"), "hold"),
        "elasticity": (Choice(("hypoelastic", "neo_hookean", "st_venant_kirchhoff"),
                              "elastic law: Hooke's law in rate form with the EOS (and J2 plasticity), or a "
                              "hyperelastic law of the deformation gradient (total_lagrangian bodies only)"),
                       "hypoelastic"),
    },
    check=_material_check,
)

BODY = Table(
    {
        "name": (Text("body name"), REQUIRED),
        "material": (Text("name of a [materials.<name>] table (voxel bodies map tissues in shape.materials)"), None),
        "shape": (SHAPE_SCHEMA, REQUIRED),
        "spacing": (Num("particle spacing dx of the cubic lattice (voxel bodies: the voxel size, derived)", "m", gt=0.0), None),
        "velocity": (Vec("initial velocity", "m/s"), _derived("zero")),
        "zones": (ArrayOf(Table({
            "region": (REGION_SCHEMA, REQUIRED),
            "material": (Text("material of the particles in the region"), REQUIRED),
        }), doc="parts of the body made of another material, bonded to the rest ([[bodies.zones]]; later zones win): "
                "a stiff shell around a soft core is one body"), list),
        "formulation": (Choice(FORMULATIONS, "updated_lagrangian: neighbours in the current configuration (fluids, "
                                             "extreme deformation); total_lagrangian: a fixed reference pair list "
                                             "and stress from the deformation gradient (solids that stay coherent: "
                                             "tension, vibration, soft tissue)"), UPDATED),
        "packing": (Choice(("lattice", "shells"), "how particles fill the shape: the cubic lattice, or concentric "
                                                  "shells (circle and sphere: a smooth surface for contact)"), "lattice"),
        "rigid": (Bool("the body moves as one rigid body under the contact, wall and gravity forces on its "
                       "particles (mass, centre and inertia from them); its trajectory is in /rigid/<name>"), False),
        "fixed": (Bool("the body's particles stay where they are (velocity 0) but keep their density and pressure "
                       "by continuity and the EOS: boundary particles of a tank or an obstacle (the dynamic boundary "
                       "of Crespo et al. 2007); bond it to the fluid it holds"), False),
        "bonded_to": (TextList("names of bodies glued to this one: bonded bodies (of one formulation) interact "
                               "through the SPH sums as one continuum; all other bodies meet through [contact]"), list),
        "split": (TextList("materials of a voxels body whose voxels become a body of their own, named "
                           "<body>_<material>: updated_lagrangian, with the body's velocity, meeting the rest through "
                           "[contact] (e.g. a fluid CSF between skull and brain, which then presses on both but can "
                           "leave either)"), list),
    }
)


def _wall_check(out, key, ctx):
    n = np.asarray(out["normal"], dtype=np.float64)
    n = n / np.max(np.abs(n))  # first to the largest component: 1e200 and 1e-200 components normalise too
    out["normal"] = [float(v) for v in n / np.linalg.norm(n)]
    if out["velocity"] is None:
        out["velocity"] = [0.0] * len(n)


WALL = Table(
    {
        "point": (Vec("a point on the wall plane", "m"), REQUIRED),
        "normal": (Vec("normal pointing towards the particles (normalised on load)", nonzero=True), REQUIRED),
        "friction": (Num("Coulomb friction coefficient", ge=0.0), 0.0),
        "stiffness": (Num("penalty stiffness factor (1: contact period about 2 pi h / c)", gt=0.0), 1.0),
        "velocity": (Vec("velocity of the wall plane (a moving rigid wall or impactor)", "m/s"), _derived("zero")),
        "mass": (Num("mass of a free rigid impactor: the contact force decelerates it (kg/m in 2D); omit for a "
                     "wall that keeps its velocity", "kg", gt=0.0), None),
    },
    check=_wall_check,
)

CONSTRAINT = Table(
    {
        "body": (Text("name of the body whose particles are constrained"), REQUIRED),
        "region": (REGION_SCHEMA, REQUIRED),
        "velocity": (Vec("prescribed velocity (zero clamps)", "m/s"), _derived("zero")),
    }
)

PROBE = Table(
    {
        "name": (Text("probe name (dataset /probes/<name>)"), REQUIRED),
        "region": (REGION_SCHEMA, REQUIRED),
        "body": (Text("only particles of this body"), None),
        "material": (Text("only particles of this material"), None),
    },
    doc="a probe: pressure and von Mises stress (mean, min, max) over the particles in a region at t = 0",
)

CASE_SCHEMA = Table(
    {
        "simulation": (SIMULATION, REQUIRED),
        "artificial_viscosity": (VISCOSITY, _derived_value("alpha 1, beta 1, epsilon 0.01, switch none",
                                                           lambda: {"alpha": 1.0, "beta": 1.0, "epsilon": 0.01,
                                                                    "switch": "none"})),
        "artificial_stress": (ARTIFICIAL_STRESS, None),
        "density_diffusion": (DENSITY_DIFFUSION, None),
        "boundary_repulsion": (BOUNDARY_REPULSION, None),
        "particle_shifting": (PARTICLE_SHIFTING, None),
        "damping": (DAMPING, None),
        "contact": (CONTACT, _derived_value("stiffness 4, distance 1, no friction",
                                            lambda: {"stiffness": 4.0, "distance": 1.0, "friction": 0.0})),
        "total_lagrangian": (TOTAL_LAGRANGIAN, _derived_value("hourglass 3, pairs stored", lambda: {
            "hourglass": 3.0, "reference_update_stretch": None, "pairs": "stored"})),
        "materials": (DictOf(MATERIAL, doc="named materials", min_items=1), REQUIRED),
        "bodies": (ArrayOf(BODY, doc="particle bodies ([[bodies]])", min_items=1), REQUIRED),
        "walls": (ArrayOf(WALL, doc="rigid planar walls ([[walls]])"), list),
        "constraints": (ArrayOf(CONSTRAINT, doc="prescribed-velocity regions ([[constraints]])"), list),
        "probes": (ArrayOf(PROBE, doc="time series of stress in regions ([[probes]]), one row per energy_interval"), list),
    }
)


@dataclasses.dataclass
class Case:
    """A validated case: plain data, SI units. `bodies[k]['points']` holds the particle positions (n, 3) [m]."""

    path: str
    name: str
    text: str
    simulation: dict
    artificial_viscosity: dict
    materials: dict
    bodies: list
    walls: list
    constraints: list
    probes: list = dataclasses.field(default_factory=list)
    artificial_stress: dict = None  # None: off
    density_diffusion: dict = None  # None: off
    total_lagrangian: dict = dataclasses.field(default_factory=lambda: {"hourglass": 3.0,
                                                                         "reference_update_stretch": None,
                                                                         "pairs": "stored"})
    contact: dict = dataclasses.field(default_factory=lambda: {"stiffness": 4.0, "distance": 1.0, "friction": 0.0})
    boundary_repulsion: dict = None
    particle_shifting: dict = None  # None: off
    damping: dict = None  # None: off
    given: frozenset = frozenset()  # simulation keys set explicitly in the file

    @property
    def dim(self):
        return self.simulation["dimension"]

    @property
    def spacing(self):
        return self.bodies[0]["spacing"]

    @property
    def num_particles(self):
        return int(sum(len(b["points"]) for b in self.bodies))

    def override(self, **changes):
        """A copy with simulation settings replaced (end_time, precision, ...), re-checked."""
        changes = {k: v for k, v in changes.items() if v is not None}
        c = dataclasses.replace(self, simulation=dict(self.simulation), given=self.given | frozenset(changes))
        for k, v in changes.items():
            node = SIMULATION.fields[k][0]
            c.simulation[k] = node.validate(v, f"simulation.{k}", Ctx(self.path, self.dim))
        _fill_derived(c.simulation, c.given)
        _sim_check(c.simulation, "simulation", Ctx(self.path, self.dim))
        return c


def load_case(path):
    """Read and validate a case file; raises CaseError (naming file and key) on any problem."""
    path = os.fspath(path)
    try:
        with open(path, "rb") as f:
            raw = f.read()
    except OSError as e:
        raise CaseError(path, f"cannot read the case file ({e.strerror})") from None
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError:
        raise CaseError(path, "is not UTF-8 text") from None
    return parse_case(text, path)


def parse_case(text, path="<string>"):
    """Validate case text; `path` names the source in error messages."""
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise CaseError(path, f"is not valid TOML: {e}") from None
    ctx = Ctx(path)
    sim_raw = data.get("simulation")
    if not isinstance(sim_raw, dict):
        ctx.fail("simulation", "missing required table [simulation]" if sim_raw is None else "must be a table")
    ctx.dim = Num(integer=True, choices=(2, 3)).validate(sim_raw.get("dimension"), "simulation.dimension", ctx) if "dimension" in sim_raw else None
    if ctx.dim is None:
        ctx.fail("simulation.dimension", "missing required key")
    out = CASE_SCHEMA.validate(data, "", ctx)
    sim = out["simulation"]
    given = frozenset(sim_raw)
    _fill_derived(sim, given)
    name = sim["name"] or os.path.splitext(os.path.basename(path))[0]
    case = Case(
        path=path,
        name=name,
        text=text,
        simulation=sim,
        artificial_viscosity=out["artificial_viscosity"],
        artificial_stress=out["artificial_stress"],
        density_diffusion=out["density_diffusion"],
        total_lagrangian=out["total_lagrangian"],
        contact=out["contact"],
        boundary_repulsion=out["boundary_repulsion"],
        particle_shifting=out["particle_shifting"],
        damping=out["damping"],
        materials=out["materials"],
        bodies=out["bodies"],
        walls=out["walls"],
        constraints=out["constraints"],
        probes=out["probes"],
        given=given,
    )
    _cross_check(case, ctx)
    return case


def _fill_derived(sim, given):
    """Fill defaults that depend on other keys; `given` are the simulation keys set explicitly."""
    if "gravity" not in given:
        sim["gravity"] = [0.0] * sim["dimension"]
    if "output_interval" not in given:
        sim["output_interval"] = sim["end_time"] / 10.0
    if "energy_interval" not in given:
        sim["energy_interval"] = sim["output_interval"] / 10.0


def _cross_check(case, ctx):
    dim = case.dim
    names = {}
    mat_names = list(case.materials)
    splits = []
    for i, b in enumerate(list(case.bodies)):
        key = f"bodies[{i}]"
        if b["name"] in names:
            ctx.fail(f"{key}.name", f"duplicate body name {b['name']!r} (also bodies[{names[b['name']]}])")
        names[b["name"]] = i
        if b["velocity"] is None:
            b["velocity"] = [0.0] * dim
        if b["shape"]["type"] == "voxels":
            if b["material"] is not None:
                ctx.fail(f"{key}.material", "a voxels body maps its tissues to materials in shape.materials")
            if b["zones"]:
                ctx.fail(f"{key}.zones", "a voxels body takes its materials from its labels (shape.materials)")
            _voxel_body(case, b, i, ctx)
            if b["split"]:
                splits.append((i, b))
            continue
        if b["split"]:
            ctx.fail(f"{key}.split", "splits the tissues of a voxels body; this body is a "
                                     f"{b['shape']['type']} of one material")
        if b["material"] is None:
            ctx.fail(f"{key}.material", "missing required key")
        if b["material"] not in case.materials:
            known = ", ".join(case.materials) or "none"
            ctx.fail(f"{key}.material", f"unknown material {b['material']!r}; defined: {known}")
        if b["spacing"] is None:
            ctx.fail(f"{key}.spacing", "missing required key")
        with np.errstate(over="ignore", invalid="ignore"):
            shape = make_shape(b["shape"], dim)
            b["_shape"] = shape
            lo, hi = shape.bounds()
            ext = (hi - lo)[:dim]
            # an upper bound on the lattice size, robust to absurd inputs (overflow gives inf, caught below)
            n_box = float(np.prod(np.maximum(ext / b["spacing"], 1.0)))
        if not np.all(np.isfinite(ext)) or not np.isfinite(n_box) or n_box > 2.0e9:
            ctx.fail(f"bodies[{i}].shape", f"with spacing {b['spacing']} m would make about {n_box:.3g} particles; "
                                           "check the shape's size and the spacing")
        if np.any(ext < b["spacing"]):
            ctx.fail(f"bodies[{i}].spacing", f"is larger than the shape ({b['spacing']} m); no particle fits")
        volumes = None
        if b["packing"] == "shells":
            if b["shape"]["type"] not in ("circle", "sphere"):
                ctx.fail(f"{key}.packing", f"\"shells\" packs circles and spheres, not a {b['shape']['type']}")
            pts, volumes = shell_points(b["shape"]["center"], b["shape"]["radius"], b["spacing"], dim)
        else:
            pts = lattice_points(shape, b["spacing"], dim)
        if len(pts) == 0:
            ctx.fail(f"bodies[{i}].spacing", "no lattice point falls inside the shape at this spacing")
        b["points"] = pts
        b["material_ids"] = np.full(len(pts), mat_names.index(b["material"]), dtype=np.int32)
        for z, zone in enumerate(b["zones"]):
            zkey = f"{key}.zones[{z}]"
            if zone["material"] not in case.materials:
                ctx.fail(f"{zkey}.material", f"unknown material {zone['material']!r}; defined: "
                                             f"{', '.join(case.materials)}")
            inside = make_shape(zone["region"], dim).contains(pts)
            if not np.any(inside):
                ctx.fail(f"{zkey}.region", "selects no particle of the body")
            b["material_ids"][inside] = mat_names.index(zone["material"])
        rho0 = np.array([case.materials[n]["density"] for n in mat_names])
        b["masses"] = rho0[b["material_ids"]] * (b["spacing"] ** dim if volumes is None else volumes)
    for i, b in splits:
        _split_voxel_body(case, b, i, names, ctx)
    spacings = [b["spacing"] for b in case.bodies]
    for i, sp in enumerate(spacings):
        if abs(sp - spacings[0]) > 1e-6 * spacings[0]:
            ctx.fail(f"bodies[{i}].spacing", f"is {sp:.6g} m but bodies[0] has {spacings[0]:.6g} m: all bodies must "
                                             "share one spacing in this version (one smoothing length)")
    for i in range(len(case.bodies)):
        for j in range(len(case.bodies)):
            if i != j and np.any(case.bodies[i]["_shape"].contains(case.bodies[j]["points"])):
                ctx.fail(
                    f"bodies[{j}].shape",
                    f"overlaps body {case.bodies[i]['name']!r} (bodies[{i}]); bodies must not share volume",
                )
    _rigid_bodies(case, ctx)
    _wall_lattice(case)
    _bond_groups(case, ctx)
    if case.particle_shifting is not None:
        if not shifted_bodies(case):
            ctx.fail("particle_shifting", "no fluid body (a material of shear modulus 0 in a free updated-Lagrangian "
                                          "body) to shift: drop the table")
        if case.particle_shifting["surface_divergence"] is None:
            case.particle_shifting["surface_divergence"] = 1.5 if case.dim == 2 else 2.75
        elif case.particle_shifting["surface_divergence"] > case.dim - 0.2:
            ctx.fail("particle_shifting.surface_divergence",
                     f"{case.particle_shifting['surface_divergence']:g} is above {case.dim - 0.2:g}: inside a "
                     f"{case.dim}D fluid the divergence of position is about {case.dim}, and particles there would "
                     "count as lying at a free surface")
    if case.boundary_repulsion is not None and not repulsion_pairs(case):
        ctx.fail("boundary_repulsion", "no fluid body (a material of shear modulus 0 in a body that is not fixed) is "
                                       "bonded to a fixed body: there is nothing to push; drop the table")
    dt_fixed = case.simulation.get("time_step")
    if case.damping is not None and dt_fixed and case.damping["coefficient"] * dt_fixed > 1.0:
        ctx.fail("damping.coefficient", f"{case.damping['coefficient']:g} 1/s times the fixed time step {dt_fixed:g} s "
                                        "is above 1: the damping kick would overshoot; lower one of them")
    for i, c in enumerate(case.constraints):
        key = f"constraints[{i}]"
        if c["body"] not in names:
            ctx.fail(f"{key}.body", f"unknown body {c['body']!r}; defined: {', '.join(names)}")
        if c["velocity"] is None:
            c["velocity"] = [0.0] * dim
        region = make_shape(c["region"], dim)
        sel = region.contains(case.bodies[names[c["body"]]]["points"])
        if not np.any(sel):
            ctx.fail(f"{key}.region", f"selects no particle of body {c['body']!r}")
        c["_region"] = region
    for i, b in enumerate(case.bodies):
        if b["fixed"]:
            if b["rigid"]:
                ctx.fail(f"bodies[{i}].fixed", "a body is either rigid (it moves) or fixed, not both")
            if any(c["body"] == b["name"] for c in case.constraints):
                ctx.fail(f"bodies[{i}].fixed", f"body {b['name']!r} is fixed as a whole: drop its [[constraints]]")
            # a zero-velocity constraint over the whole body (after the user's, so that their indices stay)
            case.constraints.append({"body": b["name"], "velocity": [0.0] * dim, "region": None,
                                     "_region": _AllPoints()})
    seen = set()
    mat_index = {n: k for k, n in enumerate(case.materials)}
    for i, pr in enumerate(case.probes):
        key = f"probes[{i}]"
        if pr["name"] in seen:
            ctx.fail(f"{key}.name", f"duplicate probe name {pr['name']!r}")
        seen.add(pr["name"])
        if pr["body"] is not None and pr["body"] not in names:
            ctx.fail(f"{key}.body", f"unknown body {pr['body']!r}; defined: {', '.join(names)}")
        if pr["material"] is not None and pr["material"] not in case.materials:
            ctx.fail(f"{key}.material", f"unknown material {pr['material']!r}; defined: {', '.join(case.materials)}")
        region = make_shape(pr["region"], dim)
        sel = []
        for bi, b in enumerate(case.bodies):
            m = region.contains(b["points"])
            if pr["body"] is not None and b["name"] != pr["body"]:
                m[:] = False
            if pr["material"] is not None:
                m &= b["material_ids"] == mat_index[pr["material"]]
            sel.append(m)
        if not any(np.any(m) for m in sel):
            moved = [b["name"] for b in case.bodies if b.get("_voxels_of") == pr["body"]
                     and (pr["material"] is None or mat_index[pr["material"]] in b["material_ids"])]
            hint = (f" of body {pr['body']!r}: its split tissue is body {moved[0]!r} now" if moved and
                    pr["material"] is not None else "")
            ctx.fail(f"{key}.region", "selects no particle" + hint)
        pr["_select"] = sel
    for i, w in enumerate(case.walls):
        pts = np.concatenate([b["points"] for b in case.bodies])
        n = np.asarray(w["normal"] + [0.0] * (3 - dim))
        p = np.asarray(w["point"] + [0.0] * (3 - dim))
        dist = (pts - p) @ n
        if np.any(dist < 0.0):
            ctx.fail(f"walls[{i}].point", "has particles behind the wall at the start (check point and normal)")
    for i, b in enumerate(case.bodies):
        if b["formulation"] == TOTAL:
            for k in np.unique(b["material_ids"]):
                name = mat_names[k]
                if case.materials[name]["johnson_cook_failure"] is not None:
                    ctx.fail(f"materials.{name}.johnson_cook_failure", f"failure needs an updated_lagrangian body; "
                                                                       f"body {b['name']!r} (bodies[{i}]) is total_lagrangian")
                if case.materials[name]["spall"] == "fail":
                    ctx.fail(f"materials.{name}.spall", f"spall = \"fail\" needs an updated_lagrangian body; "
                                                        f"body {b['name']!r} (bodies[{i}]) is total_lagrangian")
        if b["formulation"] in (TOTAL, RIGID):
            continue
        for k in np.unique(b["material_ids"]):
            name = mat_names[k]
            law = case.materials[name]["elasticity"]
            if law != "hypoelastic":
                ctx.fail(f"materials.{name}.elasticity", f"{law} needs a total_lagrangian body; body "
                                                         f"{b['name']!r} (bodies[{i}]) is {b['formulation']}")
    sim = case.simulation
    if all(b["formulation"] in (TOTAL, RIGID) for b in case.bodies):
        unused = [k for k, default in (("gradient_correction", "none"), ("sph_form", "mass"), ("density", "continuity"))
                  if sim[k] != default]
        unused += [t for t in ("artificial_stress", "density_diffusion") if getattr(case, t) is not None]
        if unused:
            warnings.warn(f"{case.path}: {', '.join(unused)} act on updated_lagrangian bodies only; every body of this "
                          "case is total_lagrangian", stacklevel=3)
    if case.density_diffusion is not None and sim["density"] != "continuity":
        ctx.fail("density_diffusion", "needs simulation.density = \"continuity\" (summation has no density equation to diffuse)")
    if sim["domain"] is not None:
        pts = np.concatenate([b["points"] for b in case.bodies])[:, :dim]
        if np.any(pts < np.asarray(sim["domain"]["min"])) or np.any(pts > np.asarray(sim["domain"]["max"])):
            ctx.fail("simulation.domain", "does not contain all particles at the start")
    if case.artificial_stress is not None:
        # measured (docs/studies/stability_cpu): a free elastic plate with the artificial stress blows up after
        # 1.4e4 steps with alpha = 0 and 4-5e4 steps with alpha = 0.05-0.5 (stable over 1e5 steps only with alpha = 1,
        # which damps the vibration out); a stiff block (G ratio 1e5) under a soft disc gains 13x its energy in 9.6e4
        # steps with alpha = 1
        warnings.warn(f"{case.path}: [artificial_stress] does not conserve mechanical energy: over long runs "
                      "(> 1e4 steps) it feeds a growing oscillation (the stability map's 1e5-step runs gain 13-140x their "
                      "energy). Use it for short tension-dominated events and watch the energy balance (energy/total "
                      "in the result)", stacklevel=3)


RIGID = "rigid"  # the formulation a rigid body's particles get (they take no part in the SPH sums)


class _AllPoints:
    """The region of a fixed body's constraint: every particle of the body."""

    def contains(self, pts):
        return np.ones(len(pts), dtype=bool)


def _has_fluid(case, b):
    """Whether body b has particles of a fluid material (shear modulus 0)."""
    names = list(case.materials)
    return any(case.materials[names[k]].get("shear_modulus") == 0.0 for k in np.unique(b["material_ids"]))


def shifted_bodies(case):
    """Indices of the bodies [particle_shifting] moves: free (not fixed, not rigid) updated-Lagrangian bodies with a
    fluid material (shear modulus 0)."""
    return [i for i, b in enumerate(case.bodies)
            if not b["fixed"] and not b["rigid"] and b["formulation"] == UPDATED and _has_fluid(case, b)]


def repulsion_pairs(case):
    """Whether some free body with a fluid material (shear modulus 0) is bonded to a fixed body: the pairs that
    [boundary_repulsion] acts on."""
    groups_fixed = {b.get("_group", 0) for b in case.bodies if b["fixed"]}
    return any(not b["fixed"] and b.get("_group", 0) in groups_fixed and _has_fluid(case, b) for b in case.bodies)


def _wall_lattice(case):
    """Warn where a fixed box or rectangle (a tank's wall) meets another one at a face it does not fill: its
    particles sit on a lattice anchored at its min corner, so where its size is not a whole number of spacings they
    stop short of its max face, and the wall that starts there leaves a gap up to 1.5 spacings wide between them,
    which water leaks through."""
    boxes = [(i, b) for i, b in enumerate(case.bodies)
             if b["fixed"] and b["shape"]["type"] in ("box", "rectangle") and b["spacing"]]
    for i, b in boxes:
        lo, hi, dx = b["shape"]["min"], b["shape"]["max"], b["spacing"]
        for k in range(len(lo)):
            n = (hi[k] - lo[k]) / dx
            if abs(n - round(n)) <= 1e-6 * max(1.0, n):
                continue
            for j, c in boxes:
                clo, chi = c["shape"]["min"], c["shape"]["max"]
                meets = j != i and abs(clo[k] - hi[k]) < 0.5 * dx and all(
                    min(hi[m], chi[m]) - max(lo[m], clo[m]) > 0.5 * dx for m in range(len(lo)) if m != k)
                if meets:
                    warnings.warn(f"{case.path}: bodies[{i}].shape ({b['name']!r}): its size along {'xyz'[k]} "
                                  f"({hi[k] - lo[k]:.6g} m) is not a whole number of spacings ({dx:.6g} m), so its "
                                  f"particles stop {(n - math.floor(n)) * dx:.3g} m short of its face at "
                                  f"{hi[k]:.6g} m, where {c['name']!r} begins: water can leak through the gap "
                                  "between them (make the size a whole number of spacings)")
                    break


def _rigid_bodies(case, ctx):
    for i, b in enumerate(case.bodies):
        if not b["rigid"]:
            continue
        key = f"bodies[{i}]"
        if len(b["points"]) < 2:
            ctx.fail(f"{key}.rigid", f"body {b['name']!r} has {len(b['points'])} particle: a rigid body needs at least 2 "
                                     "(its inertia comes from its particles)")
        if b["bonded_to"]:
            ctx.fail(f"{key}.bonded_to", "a rigid body cannot be bonded (it meets other bodies through contact)")
        for j, c in enumerate(case.constraints):
            if c["body"] == b["name"]:
                ctx.fail(f"constraints[{j}].body", f"{b['name']!r} is rigid: prescribe its motion with a moving wall, "
                                                   "or drop `rigid`")
        b["formulation"] = RIGID
    for i, b in enumerate(case.bodies):
        for k, other in enumerate(b["bonded_to"]):
            if any(o["name"] == other and o["rigid"] for o in case.bodies):
                ctx.fail(f"bodies[{i}].bonded_to[{k}]", f"{other!r} is rigid: a rigid body cannot be bonded")


def _bond_groups(case, ctx):
    """Bodies joined by `bonded_to` form one group (they share the SPH sums); each body gets b["_group"]. Bodies of
    different groups must start at least the contact distance apart."""
    names = {b["name"]: i for i, b in enumerate(case.bodies)}
    parent = list(range(len(case.bodies)))

    def root(k):
        while parent[k] != k:
            parent[k] = parent[parent[k]]
            k = parent[k]
        return k

    for i, b in enumerate(case.bodies):
        for k, other in enumerate(b["bonded_to"]):
            key = f"bodies[{i}].bonded_to[{k}]"
            if other not in names:
                ctx.fail(key, f"unknown body {other!r}; defined: {', '.join(names)}")
            j = names[other]
            if j == i:
                ctx.fail(key, f"body {other!r} is bonded to itself")
            if case.bodies[j]["formulation"] != b["formulation"]:
                ctx.fail(key, f"bonded bodies share one formulation: {b['name']!r} is {b['formulation']}, "
                              f"{other!r} is {case.bodies[j]['formulation']}")
            parent[root(i)] = root(j)
    roots = sorted({root(i) for i in range(len(case.bodies))})
    for i, b in enumerate(case.bodies):
        b["_group"] = roots.index(root(i))
    if len(roots) < 2:
        return
    d_c = case.contact["distance"] * case.bodies[0]["spacing"]
    for i, bi in enumerate(case.bodies):
        for j in range(i + 1, len(case.bodies)):
            bj = case.bodies[j]
            if bi["_group"] == bj["_group"]:
                continue
            if bi.get("_voxels_of", bi["name"]) == bj.get("_voxels_of", bj["name"]):
                continue  # tissues split from one voxel body touch at the voxel pitch by construction
            r = closest_distance(bi["points"], bj["points"], d_c)
            if r < d_c * (1.0 - 1e-9):
                ctx.fail(f"bodies[{j}].shape", f"starts {r:.4g} m from body {bi['name']!r} (bodies[{i}]), closer than "
                                               f"the contact distance {d_c:.4g} m (contact.distance x spacing): move "
                                               f"it apart, or glue the two with bodies[{j}].bonded_to")


def closest_distance(a, b, cutoff):
    """Smallest distance [m] between a point of `a` and one of `b` (n, 3), if below `cutoff` [m]; else inf."""
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    lo = np.maximum(a.min(axis=0), b.min(axis=0)) - cutoff
    hi = np.minimum(a.max(axis=0), b.max(axis=0)) + cutoff
    if np.any(lo > hi):
        return np.inf
    a = a[np.all((a >= lo) & (a <= hi), axis=1)]
    b = b[np.all((b >= lo) & (b <= hi), axis=1)]
    if len(a) == 0 or len(b) == 0:
        return np.inf
    # cells of size `cutoff`: a pair closer than it lies in neighbouring cells
    cb = np.floor((b - lo) / cutoff).astype(np.int64)
    ca = np.floor((a - lo) / cutoff).astype(np.int64)
    dims = np.maximum(cb.max(axis=0), ca.max(axis=0)) + 3
    key_b = ((cb[:, 0] + 1) * dims[1] + cb[:, 1] + 1) * dims[2] + cb[:, 2] + 1
    order = np.argsort(key_b, kind="stable")
    key_b, b = key_b[order], b[order]
    best = np.inf
    for off in np.ndindex(3, 3, 3):
        o = np.asarray(off) - 1
        c = ca + 1 + o
        key = (c[:, 0] * dims[1] + c[:, 1]) * dims[2] + c[:, 2]
        start = np.searchsorted(key_b, key, side="left")
        stop = np.searchsorted(key_b, key, side="right")
        count = stop - start
        for k in range(int(count.max()) if len(count) else 0):
            sel = count > k
            d = np.linalg.norm(a[sel] - b[start[sel] + k], axis=1)
            best = min(best, float(d.min()))
    return best


def _voxel_body(case, b, i, ctx):
    """Particles of a voxels body through sph_warp.imaging (read, Haar-reduce, segment, one particle a voxel)."""
    from .imaging import voxel_body
    from .shapes import VoxelShape

    key = f"bodies[{i}].shape"
    spec = {k: v for k, v in b["shape"].items() if k != "type" and v is not None}
    base = os.path.dirname(os.path.abspath(case.path)) if os.path.exists(case.path) else os.getcwd()
    densities = {n: m["density"] for n, m in case.materials.items()}
    from .simulation import default_device  # a GPU if present: the Warp there may have no CPU compiler

    vp = voxel_body(spec, base_dir=base, source=case.path, key=key, material_names=list(case.materials),
                    densities=densities, dim=case.dim, device=default_device())
    if vp.anisotropy > 1.5:
        ctx.fail(f"{key}.levels", f"gives voxels of {np.round(np.asarray(vp.spacing) * 1e3, 4).tolist()} mm "
                                  f"(anisotropy {vp.anisotropy:.2f} > 1.5): one smoothing length cannot serve them; "
                                  "use per-axis levels [lx, ly, lz] to even them out")
    derived = vp.voxel_volume ** (1.0 / case.dim)
    if b["spacing"] is not None and abs(b["spacing"] - derived) > 0.01 * derived:
        ctx.fail(f"bodies[{i}].spacing", f"is {b['spacing']} m but the voxels are {derived:.6g} m; omit it")
    b["spacing"] = derived
    b["points"] = vp.points
    b["material_ids"] = vp.material_id.astype(np.int32)
    b["masses"] = vp.mass
    b["tissue_counts"] = vp.counts()
    b["_shape"] = VoxelShape(vp, case.dim)


def _split_voxel_body(case, b, i, names, ctx):
    """Move the voxels of each material in b["split"] into a body of its own (appended to case.bodies): an
    updated-Lagrangian body named <body>_<material>, in a bond group of its own, with b's velocity."""
    from types import SimpleNamespace

    from .shapes import VoxelShape

    mat_names = list(case.materials)
    used = {mat_names[k] for k in np.unique(b["material_ids"])}
    keep = np.ones(len(b["points"]), dtype=bool)
    new = []
    for k, name in enumerate(b["split"]):
        key = f"bodies[{i}].split[{k}]"
        if name not in used:
            ctx.fail(key, f"{name!r} is no material of this body's voxels; they hold {', '.join(sorted(used))}")
        sel = b["material_ids"] == mat_names.index(name)
        if np.all(sel | ~keep):
            ctx.fail(key, f"would leave body {b['name']!r} without particles")
        body_name = f"{b['name']}_{name}"
        if body_name in names:
            ctx.fail(key, f"makes a body {body_name!r}, a name bodies[{names[body_name]}] already has")
        keep &= ~sel
        new.append((body_name, name, sel))

    def shape_of(sel):
        return VoxelShape(SimpleNamespace(points=b["points"][sel], spacing=b["_shape"].spacing,
                                          voxel_volume=b["spacing"] ** case.dim), case.dim)

    for body_name, name, sel in new:
        nb = dict(b)
        nb.update(name=body_name, formulation=UPDATED, split=[], bonded_to=[], fixed=False, rigid=False,
                  _voxels_of=b["name"],
                  points=b["points"][sel], material_ids=b["material_ids"][sel], masses=b["masses"][sel],
                  tissue_counts={name: int(sel.sum())},
                  _shape=shape_of(sel))
        names[body_name] = len(case.bodies)
        case.bodies.append(nb)
    b["_shape"] = shape_of(keep)
    for f in ("points", "material_ids", "masses"):
        b[f] = b[f][keep]
    # (b["tissue_counts"] stays the segmentation's voxel count of every tissue, split or not)


def key_reference():
    """Markdown table of every case-file key."""
    return markdown(CASE_SCHEMA)


if __name__ == "__main__":
    print(key_reference())
