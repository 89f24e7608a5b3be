"""The README's Python example, run as written: the one ``python`` block of
the repository's front page is executed, and what it computes is checked,
so the page cannot show code that no longer runs or answers differently."""

from __future__ import annotations

import contextlib
import io
import re
from pathlib import Path

import pandas as pd
import pytest

README = Path(__file__).resolve().parents[2] / "README.md"


def readme_python_blocks() -> list[str]:
    return re.findall(r"^```python\n(.*?)^```$", README.read_text(), flags=re.S | re.M)


def test_the_readme_has_one_python_example_of_at_most_a_dozen_lines() -> None:
    blocks = readme_python_blocks()
    assert len(blocks) == 1, f"{len(blocks)} python blocks in {README}"
    assert len(blocks[0].splitlines()) <= 12


def test_the_readme_python_example_runs_and_computes_the_papers_figures() -> None:
    (code,) = readme_python_blocks()
    names: dict[str, object] = {}
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        exec(compile(code, str(README), "exec"), names)  # noqa: S102 - the README's own code
    # Hover on the paper's 3.53 kg vehicle: thrust m g, level, no servo motion.
    cmd = names["cmd"]
    assert cmd["status"] == "nominal"
    assert cmd["thrust_n"] == pytest.approx(3.53 * 9.81, rel=1e-3)
    assert all(abs(a) < 1e-9 for a in cmd["attitude_rpy"])
    # Fig. 6's 3 N string against K_v = 25: the reference moves by about F / K_v.
    run = names["run"]
    assert run["metrics"]["steady_reference_shift_y_m"] == pytest.approx(3.0 / 25.0, rel=0.15)
    # 2 controllers x 2 stiffnesses x 10 seeds, one row each.
    df = names["df"]
    assert isinstance(df, pd.DataFrame)
    assert len(df) == 40
    assert set(df["controller"]) == {"paper-compliant", "paper-soft"}
    assert "nominal" in out.getvalue()
