"""Write the self-contained variant files ``shelf.xml`` and ``free.xml`` from the sources in ``src/``.

Why this exists: the two variants share one robot (``src/pelvis_tree.xml`` and friends), which MuJoCo
could pull in with ``<include>`` directly, but pinocchio 4.1's MJCF parser ignores ``<include>`` and
would see a robot without a body. So the files that the spec names, and that both MuJoCo and
``pin.buildModelFromMJCF`` load, are the sources with every include spliced in as text (comments
kept). Edit ``src/``, then run::

    .venv/bin/python robots/humanoid/build_variants.py          # rewrite shelf.xml and free.xml
    .venv/bin/python robots/humanoid/build_variants.py --check  # exit 1 if they are stale

tests/test_robot_models.py runs the check, so a stale variant fails the suite.
"""

from __future__ import annotations

import re
import sys
import textwrap
from pathlib import Path

HERE = Path(__file__).resolve().parent
SRC = HERE / "src"
VARIANTS = ("shelf.xml", "free.xml")

_INCLUDE = re.compile(r'^(?P<indent>[ \t]*)<include\s+file="(?P<file>[^"]+)"\s*/>\s*$')


def _inner(path: Path) -> str:
    """The children of an included file's <mujoco> root, dedented and expanded in turn."""
    text = expand(path).strip()
    if not (text.startswith("<mujoco>") and text.endswith("</mujoco>")):
        raise ValueError(f"{path}: an included file must be <mujoco> ... </mujoco> with nothing outside")
    return textwrap.dedent(text[len("<mujoco>") : -len("</mujoco>")].strip("\n"))


def expand(path: Path) -> str:
    """The text of ``path`` with each ``<include file="..."/>`` line replaced by that file's children.

    As in MuJoCo, include paths are relative to ``src/`` and an include stands on a line of its own.
    """
    out: list[str] = []
    for line in path.read_text().splitlines():
        m = _INCLUDE.match(line)
        if m is None:
            out.append(line)
            continue
        included = SRC / m["file"]
        out.append(f"{m['indent']}<!-- ===== begin {m['file']} ===== -->")
        out.append(textwrap.indent(_inner(included), m["indent"]))
        out.append(f"{m['indent']}<!-- ===== end {m['file']} ===== -->")
    return "\n".join(out) + "\n"


def render(variant: str) -> str:
    header = (
        f"<!-- GENERATED from src/{variant} by build_variants.py: do not edit. Edit the files in src/ and\n"
        "     rerun it (pinocchio's MJCF parser does not follow <include>, so this file is self-contained). -->\n"
    )
    return header + expand(SRC / variant)


def main(argv: list[str]) -> int:
    check = "--check" in argv
    stale = []
    for variant in VARIANTS:
        target = HERE / variant
        text = render(variant)
        if target.exists() and target.read_text() == text:
            continue
        if check:
            stale.append(variant)
        else:
            target.write_text(text)
            print(f"wrote {target}")
    if stale:
        print(f"stale: {', '.join(stale)}; run: python {Path(__file__).name}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
