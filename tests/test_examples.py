"""The chapter's example scripts run headless on a reduced horizon and say what they show."""

from __future__ import annotations

import re
import subprocess
from pathlib import Path

import pytest

from eval import examples

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def results(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict]:
    """The CLI's run, and each example's numbers as the CLI got them (recorded, not rerun)."""
    out = tmp_path_factory.mktemp("examples")
    got: dict = {}

    def recording(name, fn):
        def run(*args, **kwargs):
            got[name] = fn(*args, **kwargs)
            return got[name]

        return run

    with pytest.MonkeyPatch.context() as mp:
        for name, fn in list(examples.EXAMPLES.items()):
            mp.setitem(examples.EXAMPLES, name, recording(name, fn))
        assert examples.main(["--out", str(out), "--quick"]) == 0
    assert set(got) == set(examples.EXAMPLES)
    return out, got


def test_every_figure_is_written(results) -> None:
    out, _ = results
    for name in ("example_9_3", "figure_9_2", "figure_9_8_paths", "figure_9_8_h", "cruise_clf_cbf"):
        path = out / f"{name}.png"
        assert path.exists() and path.stat().st_size > 10_000, name


def test_the_numbers_say_what_the_figures_show(results) -> None:
    _, r = results
    ex = r["example_9_3"]
    assert ex["max_abs_u_clf_large_x"] < 0.1 * ex["max_abs_u_fl_large_x"]
    # both decay; the CLF loop decays faster (it uses the -x^3 term, as Figure 9.3 shows)
    assert all(abs(fl) < 0.2 and abs(cl) < abs(fl) for fl, cl in ex["final_states"].values())
    arm = r["three_link"]
    assert arm["unshielded_violation_steps"] > 0 and arm["shielded_violation_steps"] == 0
    assert arm["shielded_final_distance"] < 0.1
    acc = r["cruise_clf_cbf"]
    assert acc["violation_steps"] == 0 and acc["max_speed"] > acc["initial_speed"] + 3


def test_full_run_writes_the_animation(tmp_path: Path) -> None:
    result = examples.three_link(tmp_path, quick=False)
    assert (tmp_path / "figure_9_8.gif").exists()
    assert str(tmp_path / "figure_9_8.gif") in result["figures"]


def _recipe(target: str) -> str:
    """The recipe of ``target`` in the Makefile (its tab-indented lines, continuations joined)."""
    lines = (ROOT / "Makefile").read_text().splitlines()
    start = next(i for i, line in enumerate(lines) if line.startswith(f"{target}:"))
    body = []
    for line in lines[start + 1 :]:
        if not line.startswith("\t"):
            break
        body.append(line.strip().rstrip("\\"))
    return " ".join(body)


def _tracked(path: str) -> bool:
    """Whether git tracks anything under ``path``, or would track a new file there."""
    listed = subprocess.run(["git", "ls-files", path], cwd=ROOT, capture_output=True, text=True)
    ignored = subprocess.run(
        ["git", "check-ignore", "-q", f"{path.rstrip('/')}/probe.png"], cwd=ROOT
    )
    return bool(listed.stdout.strip()) or ignored.returncode != 0


@pytest.mark.skipif(not (ROOT / ".git").exists(), reason="needs the git checkout")
def test_make_examples_writes_no_tracked_file() -> None:
    """``make examples`` and the CLI's default write into an ignored folder; only ``make
    figures`` (asked for explicitly) rewrites the README's tracked ``docs/figures``."""
    out = re.search(r"--out (\S+)", _recipe("examples"))
    assert out is not None and not _tracked(out.group(1)), out
    assert not _tracked(str(examples.DEFAULT_OUT))
    assert "--out docs/figures" in _recipe("figures") and _tracked("docs/figures")
