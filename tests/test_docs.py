"""The user documents stay in step with the code: the guide's key reference is the one the schema generates (it cannot
drift from what the loader accepts), the README's commands and links point at what exists, and every case
validates."""

import os

from sph_warp.case import key_reference


def test_guide_key_reference_is_current(root):
    with open(os.path.join(root, "docs", "guide", "case-keys.md")) as f:
        guide = f.read()
    assert key_reference() in guide, "regenerate the key table of docs/guide/case-keys.md with `sph-warp keys`"


def test_readme_is_short_and_its_links_and_cases_exist(root):
    import re

    with open(os.path.join(root, "README.md")) as f:
        readme = f.read()
    assert len(readme.splitlines()) <= 150
    first = readme.splitlines()[:10]
    assert any("sph-warp run cases/quickstart.toml" in line for line in first)
    assert any("pytest" in line for line in first)
    for target in re.findall(r"\]\(([^)#]+)\)", readme):
        if not target.startswith("http"):
            assert os.path.exists(os.path.join(root, target)), target
    for name in re.findall(r"`([a-z0-9_()]+\.toml)`", readme):
        for variant in ([name.replace("(_2d)", ""), name.replace("(_2d)", "_2d")] if "(_2d)" in name else [name]):
            assert os.path.exists(os.path.join(root, "cases", variant)), variant
    for page in os.listdir(os.path.join(root, "docs", "guide")):
        assert f"docs/guide/{page}" in readme, page


def test_every_case_in_cases_folder_validates(root):
    from sph_warp import load_case

    folder = os.path.join(root, "cases")
    names = [n for n in os.listdir(folder) if n.endswith(".toml")]
    assert "quickstart.toml" in names
    for n in names:
        load_case(os.path.join(folder, n))


def _documents(root):
    paths = [os.path.join(root, "README.md")]
    guide = os.path.join(root, "docs", "guide")
    paths += [os.path.join(guide, p) for p in sorted(os.listdir(guide)) if p.endswith(".md")]
    out = []
    for p in paths:
        with open(p) as f:
            out.append((os.path.relpath(p, root), f.read()))
    return out


PLACEHOLDERS = {"CASE.toml": "cases/quickstart.toml", "CASE": "cases/quickstart.toml", "RESULT.h5": "out/r.h5",
                "RESULT": "out/r.h5", "N": "1", "K": "10", "T": "1e-3", "DIR": "out", "FILE": "out/c.h5",
                "NAME": "list", "MOVIE": "m.mp4"}


def _commands(text):
    """The literal `sph-warp ...` command lines of a document (in backticks or in indented blocks), with the
    placeholders (CASE.toml, RESULT.h5, N, DIR, ...) filled in; synopses with [optional] parts, alternatives or
    ellipses are left out."""
    import re

    found = re.findall(r"`(sph-warp [^`]+)`", text)
    found += [line.strip().split(" && ")[-1] for line in text.splitlines()
              if line.startswith("    ") and "sph-warp " in line]
    cmds = []
    for c in found:
        c = c[c.index("sph-warp "):].strip()
        if any(s in c for s in ("[", "...", "|", "<")):
            continue
        cmds.append([PLACEHOLDERS.get(t, t) for t in c.split()[1:]])
    return cmds


def test_documented_commands_parse(root):
    """Every literal command in the README and the guide parses with the CLI as it is (sub-command, options and
    their values); `sph-warp study NAME` names a study that exists."""
    from sph_warp.cli import _parser
    from sph_warp.study_cli import study_names

    parser = _parser()
    seen = 0
    for name, text in _documents(root):
        for args in _commands(text):
            seen += 1
            try:
                ns = parser.parse_args(args)
            except SystemExit:
                raise AssertionError(f"{name}: `sph-warp {' '.join(args)}` does not parse") from None
            if ns.command == "study":
                assert args[1] in study_names() + ["list"], f"{name}: no study {args[1]!r}"
    assert seen >= 10


def test_guide_python_blocks_use_what_exists(root):
    """Every ```python block of the README and the guide compiles, and every name it imports from sph_warp, and
    every sph_warp.<attribute> it uses, exists (the blocks are not run: they start simulations)."""
    import ast
    import importlib
    import re

    blocks = 0
    for name, text in _documents(root):
        for code in re.findall(r"```python\n(.*?)```", text, flags=re.S):
            blocks += 1
            tree = ast.parse(code, filename=name)
            for node in ast.walk(tree):
                if isinstance(node, ast.ImportFrom) and (node.module or "").startswith("sph_warp"):
                    mod = importlib.import_module(node.module)
                    for alias in node.names:
                        assert hasattr(mod, alias.name), f"{name}: {node.module} has no {alias.name}"
                elif isinstance(node, ast.Import):
                    for alias in node.names:
                        if alias.name.startswith("sph_warp"):
                            importlib.import_module(alias.name)
                elif isinstance(node, ast.Attribute) and isinstance(node.value, ast.Name) and node.value.id == "sph_warp":
                    assert hasattr(importlib.import_module("sph_warp"), node.attr), f"{name}: no sph_warp.{node.attr}"
    assert blocks >= 2


def test_guide_lists_every_study(root):
    """docs/guide/studies.md has a row for every study `sph-warp study list` knows."""
    from sph_warp.study_cli import study_names

    with open(os.path.join(root, "docs", "guide", "studies.md")) as f:
        page = f.read()
    for name in study_names():
        assert f"| `{name}` |" in page, name
