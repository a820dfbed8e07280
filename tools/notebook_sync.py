"""Write notebooks/NAME.ipynb from its jupytext percent script notebooks/NAME.py (the reviewed form), without
jupytext: python3 tools/notebook_sync.py [notebooks/NAME.py ...] (default: every script). Outputs are not kept;
tests/test_notebooks.py checks that the two agree."""

import glob
import json
import os
import sys

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, os.path.join(ROOT, "tests"))

from test_notebooks import percent_cells  # noqa: E402 (the parser the test holds the notebooks to)

META = {
    "jupytext": {"formats": "ipynb,py:percent"},
    "kernelspec": {"display_name": "Python 3", "language": "python", "name": "python3"},
    "language_info": {"name": "python", "pygments_lexer": "ipython3"},
}


def notebook(script):
    with open(script) as f:
        cells = percent_cells(f.read())
    out = []
    for i, (kind, src) in enumerate(cells):
        lines = src.split("\n")
        source = [line + "\n" for line in lines[:-1]] + [lines[-1]]
        cell = {"cell_type": kind, "id": f"cell-{i:02d}", "metadata": {}, "source": source}
        if kind == "code":
            cell.update(execution_count=None, outputs=[])
        out.append(cell)
    return {"cells": out, "metadata": META, "nbformat": 4, "nbformat_minor": 5}


def main(paths):
    for script in paths or sorted(glob.glob(os.path.join(ROOT, "notebooks", "*.py"))):
        path = os.path.splitext(script)[0] + ".ipynb"
        with open(path, "w") as f:
            json.dump(notebook(script), f, indent=1, ensure_ascii=False)
            f.write("\n")
        print(path)


if __name__ == "__main__":
    main(sys.argv[1:])
