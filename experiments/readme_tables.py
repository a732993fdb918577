"""Write the seeded result tables in README.md and docs/ from the sweeps' ``summary.json`` files.

The tool is ``taichi_quad.lab.readme_tables`` (its docstring says more); ``--help`` lists the flags.
"""
import sys
from pathlib import Path

from taichi_quad.lab.readme_tables import main

if __name__ == "__main__":
    sys.exit(main(["--root", str(Path(__file__).resolve().parents[1]), *sys.argv[1:]]))
