"""Compile the renderer's modules for a CUDA arch without a GPU (NVRTC only): the splat, grid and ray-cast modules
(every shading, with and without empty-space skipping) for both grid precisions. Catches CUDA-only compile errors
(and differences between Warp versions) before a device lease; `--registers` then prints each ray-cast kernel's
registers and stack frame from the cubins (.nv.info).

    PYTHONPATH=/path/to/other/warp:. python3 tools/aot_check.py [arch] [--registers]
"""
import glob
import os
import struct
import sys
import tempfile

import warp as wp


def cubin_resources(path):
    """{kernel name: {'regs': registers a thread, 'frame': stack frame bytes}} of the kernels in a cubin, from the
    ELF's .nv.info attributes (EIATTR_REGCOUNT 0x2f, EIATTR_FRAME_SIZE 0x11 hold (symbol index, value))."""
    b = open(path, "rb").read()
    shoff = struct.unpack_from("<Q", b, 0x28)[0]
    shentsize, shnum, shstrndx = struct.unpack_from("<HHH", b, 0x3A)
    hdrs = [struct.unpack_from("<IIQQQQIIQQ", b, shoff + i * shentsize) for i in range(shnum)]

    def name(off, table):
        return b[table + off: b.index(b"\0", table + off)].decode()

    symtab = next(h for h in hdrs if h[1] == 2)  # SHT_SYMTAB; its sh_link names the string table
    symbols = [struct.unpack_from("<IBBHQQ", b, symtab[4] + i * 24)[0] for i in range(symtab[5] // 24)]
    out = {}
    for h in hdrs:
        if name(h[0], hdrs[shstrndx][4]) != ".nv.info":
            continue
        d, i = b[h[4]: h[4] + h[5]], 0
        while i + 2 <= len(d):
            fmt, attr = d[i], d[i + 1]
            if fmt == 0x04:  # EIFMT_SVAL: u16 size, payload
                size = struct.unpack_from("<H", d, i + 2)[0]
                if attr in (0x2F, 0x11) and size >= 8:
                    sym, value = struct.unpack_from("<II", d, i + 4)
                    kernel = name(symbols[sym], hdrs[symtab[6]][4])
                    out.setdefault(kernel, {})["regs" if attr == 0x2F else "frame"] = value
                i += 4 + size
            elif fmt in (0x02, 0x03):  # EIFMT_BVAL, EIFMT_HVAL
                i += 4
            elif fmt == 0x01:  # EIFMT_NVAL
                i += 2
            else:
                break
    return out


def main():
    wp.config.quiet = True
    wp.init()
    from sph_warp import render

    args = [a for a in sys.argv[1:] if not a.startswith("--")]
    arch = int(args[0]) if args else 90
    out = tempfile.mkdtemp(prefix="aot_")
    mods = [render._splat_kernels(kind, dim, real, prec).module for kind in ("cubic_spline", "wendland_c2")
            for dim in (3, 2) for real in (wp.float32, wp.float64) for prec in render.GRID_PRECISIONS]
    casts = {}
    for prec in render.GRID_PRECISIONS:
        mods.append(render._grid_kernels(prec).module)
        for shading in ("none", "cell", "central"):
            for skip, surface in ((True, False), (False, False), (True, True)):
                m = render._raycast_kernel(shading, skip, prec, surface).module
                casts[m.name] = f"ray cast {prec} {shading:7s} skip_empty={skip}" + (" surface" if surface else "")
                mods.append(m)
    for m in mods:
        wp.compile_aot_module(m, arch=arch, use_ptx=False, module_dir=out)
        print("ok", m.name, flush=True)
    print(f"warp {wp.__version__}: {len(mods)} modules compiled for sm_{arch} in {out}")
    if "--registers" in sys.argv:
        for name, what in casts.items():
            for path in glob.glob(os.path.join(out, f"wp_{name}_*.cubin")):
                for kernel, res in cubin_resources(path).items():
                    if kernel.endswith("_cuda_kernel_forward"):  # (not the slow-path helpers beside it)
                        print(what, res)


if __name__ == "__main__":
    main()
