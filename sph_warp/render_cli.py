"""Command-line pieces of the renderer, wired into sph_warp.cli:

    sph-warp run CASE --movie out.mp4 --field von_mises [--every K] [--style surface|volume|slice] ...
    sph-warp render RESULT.h5 --frame N --out image.png [--view [MOVIE]] [--field ...] [--slice y]

`add_run_arguments(run_parser)` adds the movie options to `run`; `make_observers(args, sim)` turns them into
Simulation observers (call `close_observers` after the run); `add_render_command(subparsers)` and
`cmd_render(args)` implement `render`. Bad input raises sph_warp.errors.InputError (exit code 2).
"""

import os
import sys

from .errors import EXIT_OK, InputError
from .movie import FIELDS, VIEW_STYLES, MovieObserver, check_field
from .render import GRID_PRECISIONS

__all__ = ["add_run_arguments", "make_observers", "close_observers", "add_render_command", "cmd_render",
           "parse_camera", "parse_size", "parse_range", "parse_bounds", "parse_resolution", "parse_slice"]

DEFAULT_EVERY = 20


def _add_view_arguments(p, render=False):
    p.add_argument("--field", default=None,
                   help=f"field to render: {', '.join(FIELDS)} (default von_mises"
                        + ("; with --view the movie's)" if render else ")"))
    p.add_argument("--style", default=None, choices=VIEW_STYLES,
                   help="3D frames: surface (default: the bodies' surfaces coloured by the field, and the walls), "
                        "volume (the field as a translucent volume) or slice (the field on a plane, see --slice)")
    p.add_argument("--slice", default=None, metavar="AXIS[,POS]",
                   help="the plane of --style slice: x, y or z, at POS [m] (default: the axis nearest the line of "
                        "sight, through the middle of the bodies); implies --style slice")
    p.add_argument("--bodies", default=None, metavar="NAME[,NAME]",
                   help="draw only these bodies (e.g. the water, not its tank; default: all)")
    p.add_argument("--camera", default=None, metavar="AZ,EL[,DIST]",
                   help="orbit camera: azimuth and elevation [deg] about z, distance [m] (default: across the "
                        "impact direction, fitted to the bodies)")
    p.add_argument("--resolution", default=None, metavar="N|auto",
                   help="grid nodes along the longest edge of the box around the bodies (default auto: two per "
                        "smoothing length, at most 512)")
    p.add_argument("--image-size", default=None, metavar="WxH", help="rendered image of the field [pixels] (default 640x480; the colour "
                                                                            "bar adds a strip on the right)")
    p.add_argument("--range", default=None, metavar="VMIN,VMAX",
                   help="colour range in the field's units (default: von Mises 0..yield stress, else per frame); "
                        "a negative VMIN needs the = form: --range=-1e6,1e6")
    p.add_argument("--bounds", default=None, metavar="follow|fixed|X0,Y0,Z0,X1,Y1,Z1",
                   help="grid box: follow the particles (default), fixed at frame 0's box, or corners [m]")
    p.add_argument("--shading", default=None, choices=("cell", "central", "none"),
                   help="gradient shading: cell (the trilinear cell's own gradient, no extra memory reads; "
                        "default), central (central differences: smoother highlights, slower), none")
    p.add_argument("--no-shading", action="store_true", help="no gradient shading (same as --shading none)")
    p.add_argument("--grid-precision", default=None, choices=GRID_PRECISIONS,
                   help="precision of the render grid's sums: f32 (default) or f16 (half the memory and memory "
                        "traffic; values to a few 1e-3 of the range of the field's values)")


def add_run_arguments(run_parser):
    """Add --movie, --field, --every, --camera, --resolution, --image-size, --range, --bounds, --shading,
    --no-shading, --grid-precision, --fps to the `run` sub-parser."""
    g = run_parser.add_argument_group("movie (renders while the simulation runs; needs opencv-python-headless)")
    g.add_argument("--movie", default=None, metavar="PATH", help="write an mp4 of the rendered field")
    g.add_argument("--every", type=int, default=None, metavar="K",
                   help=f"render every K steps (default {DEFAULT_EVERY})")
    g.add_argument("--fps", type=float, default=24.0, help="frames per second of the movie (default 24)")
    _add_view_arguments(g)
    return run_parser


def _floats(text, name, counts):
    try:
        vals = [float(v) for v in str(text).split(",")]
    except ValueError:
        vals = None
    if vals is None or len(vals) not in counts:
        want = " or ".join(str(c) for c in counts)
        raise InputError(name, f"expected {want} comma-separated numbers, got {text!r}")
    return vals


def parse_camera(text):
    """'AZ,EL' or 'AZ,EL,DIST' -> (azimuth [deg], elevation [deg], distance [m] or None); None passes."""
    if text is None:
        return None
    v = _floats(text, "--camera", (2, 3))
    if len(v) == 3 and not v[2] > 0.0:
        raise InputError("--camera", f"distance must be > 0 m, got {v[2]}")
    if not -90.0 <= v[1] <= 90.0:
        raise InputError("--camera", f"elevation must lie in [-90, 90] degrees, got {v[1]}")
    return (v[0], v[1], v[2] if len(v) == 3 else None)


def parse_resolution(text):
    """'auto' -> None, else an int >= 2 (grid nodes along the longest edge)."""
    if text is None or str(text) == "auto":
        return None
    try:
        n = int(text)
    except ValueError:
        n = 0
    if n < 2 or n > 4096:
        raise InputError("--resolution", f"must be 'auto' or a node count in 2..4096, got {text!r}")
    return n


def parse_size(text):
    """'WxH' -> (width, height) [pixels]."""
    try:
        w, h = (int(v) for v in str(text).lower().split("x"))
    except ValueError:
        raise InputError("--image-size", f"expected WIDTHxHEIGHT, got {text!r}") from None
    if w < 1 or h < 1 or w > 16384 or h > 16384:
        raise InputError("--image-size", f"width and height must lie in 1..16384 pixels, got {text!r}")
    return w, h


def parse_range(text):
    """'VMIN,VMAX' -> (vmin, vmax); None passes."""
    if text is None:
        return None
    v = _floats(text, "--range", (2,))
    if not v[1] > v[0]:
        raise InputError("--range", f"needs VMIN < VMAX, got {text!r}")
    return (v[0], v[1])


def parse_bounds(text):
    """'follow' | 'fixed' | 'X0,Y0,Z0,X1,Y1,Z1' [m]."""
    if text in (None, "follow", "fixed"):
        return text or "follow"
    v = _floats(text, "--bounds", (6,))
    if not all(b > a for a, b in zip(v[:3], v[3:])):
        raise InputError("--bounds", f"needs X0 < X1, Y0 < Y1, Z0 < Z1, got {text!r}")
    return (tuple(v[:3]), tuple(v[3:]))


VIEW_DEFAULTS = {"field": "von_mises", "resolution": "auto", "image_size": "640x480", "bounds": "follow",
                 "shading": "cell", "grid_precision": "f32", "style": "surface"}
"""The view options' defaults (argparse leaves them None, so that `render --view` can tell what was given)."""


def _settings(args, given_only=False):
    """FrameSettings keywords from the view options (`field` apart); only those given on the command line when
    `given_only` (the rest then come from a stored view)."""
    def opt(name):
        v = getattr(args, name)
        return VIEW_DEFAULTS.get(name) if v is None and not given_only else v

    out = {}
    if opt("resolution") is not None:
        out["resolution"] = parse_resolution(opt("resolution"))
    if opt("image_size") is not None:
        out["width"], out["height"] = parse_size(opt("image_size"))
    if args.camera is not None or not given_only:
        out["camera"] = parse_camera(args.camera)
    if args.range is not None or not given_only:
        out["vrange"] = parse_range(args.range)
    if opt("bounds") is not None:
        out["bounds"] = parse_bounds(opt("bounds"))
    if args.no_shading or opt("shading") is not None:
        out["shading"] = "none" if args.no_shading else opt("shading")
    if opt("grid_precision") is not None:
        out["precision"] = opt("grid_precision")
    if args.slice is not None:
        out["slice"] = parse_slice(args.slice)
        out["style"] = "slice"
        if args.style not in (None, "slice"):
            raise InputError("--slice", f"draws a slice; it cannot go with --style {args.style}")
    elif opt("style") is not None:
        out["style"] = opt("style")
    if getattr(args, "bodies", None) is not None:
        names = tuple(b.strip() for b in args.bodies.split(",") if b.strip())
        if not names:
            raise InputError("--bodies", "name at least one body")
        out["bodies"] = names
    return out


def parse_slice(text):
    """'AXIS' or 'AXIS,POS' -> (axis, position [m] or None)."""
    from .movie import slice_plane

    try:
        return slice_plane(str(text))
    except ValueError as e:
        raise InputError("--slice", str(e)) from None


def _field(args):
    return check_field(args.field or VIEW_DEFAULTS["field"])


def make_observers(args, sim):
    """Observers for Simulation.run from the parsed `run` arguments: [] without --movie, else one
    MovieObserver. Validates everything before the run starts (InputError)."""
    if getattr(args, "movie", None) is None:
        return []
    every = DEFAULT_EVERY if args.every is None else args.every
    if every < 1:
        raise InputError("--every", f"must be >= 1 step, got {every}")
    if not args.fps > 0.0:
        raise InputError("--fps", f"must be > 0, got {args.fps}")
    settings = _settings(args)
    if sim.model.dim == 2:
        settings["camera"] = None
    if os.path.isdir(args.movie):
        raise InputError(args.movie, "is a folder; give the movie's file name", key="--movie")
    return [MovieObserver(args.movie, field=_field(args), every=every, fps=args.fps, **settings)]


def close_observers(observers, quiet=False):
    """Finish what the observers write (the mp4) and print their summaries."""
    for o in observers:
        close = getattr(o, "close", None)
        if close is not None:
            close()
        if not quiet and hasattr(o, "summary"):
            print(f"sph-warp: {o.summary()}", file=sys.stderr, flush=True)


def add_render_command(subparsers):
    """Add `render RESULT.h5 [--frame N] --out IMAGE [--field F] ...` to the CLI's sub-parsers."""
    r = subparsers.add_parser("render", help="render a stored frame of a result file to an image")
    r.add_argument("result", nargs="?", default=None, help="result file (HDF5) written by `sph-warp run`")
    r.add_argument("--frame", type=int, default=-1, help="frame index (default -1: the last)")
    r.add_argument("--out", required=True, help="image file (.png; other formats need opencv)")
    r.add_argument("--device", default=None, help="cpu | cuda:0 | ... (default: a GPU if present)")
    r.add_argument("--view", nargs="?", const=True, default=None, metavar="MOVIE",
                   help="render as the run's movie did: the view settings stored in the result for that movie "
                        "(its file name; without one, the only stored movie; put it after RESULT); the view "
                        "options given here override them")
    _add_view_arguments(r, render=True)
    return r


def cmd_render(args):
    """`sph-warp render`: writes args.out; returns the exit code."""
    from .movie import render_result
    from .render import write_image

    view = getattr(args, "view", None)
    if args.result is None:
        # `render --view RESULT.h5 ...`: argparse gave the result file to --view
        if isinstance(view, str) and view.endswith((".h5", ".hdf5")):
            args.result, view = view, True
        else:
            raise InputError("result", "give the result file (HDF5) written by `sph-warp run`: "
                                       "sph-warp render RESULT.h5 --out image.png [--view [MOVIE]]")
    settings = _settings(args, given_only=view is not None)
    field = _field(args) if view is None or args.field is not None else None
    if not os.path.isfile(args.result):
        raise InputError(args.result, "no such file")
    out_dir = os.path.dirname(os.path.abspath(args.out))
    if not os.path.isdir(out_dir):
        raise InputError(args.out, "the folder of the output image does not exist", key="--out")
    import warp as wp

    wp.config.log_level = wp.LOG_WARNING
    wp.init()
    device = args.device
    if device is not None:
        try:
            device = wp.get_device(device).alias
        except Exception:
            names = ", ".join(d.alias for d in wp.get_devices())
            raise InputError("--device", f"unknown device {device!r}; available: {names}") from None
    image = render_result(args.result, args.frame, field, device=device, view=view, **settings)
    write_image(args.out, image)
    what = field or ("the stored view's field" if view is True else f"the field of view {view}")
    print(f"sph-warp: frame {args.frame} of {args.result} ({what}) -> {args.out}", file=sys.stderr)
    return EXIT_OK

