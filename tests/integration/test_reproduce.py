"""`tubefly reproduce --quick` writes every file it promises."""

import json
import subprocess
import sys

FIGURES = [
    "fig04_world1_paths.png",
    "fig05_world2_paths.png",
    "fig06_wind_profiles.png",
    "fig09_pid_error_sine.png",
    "fig09_pid_error_steps.png",
    "fig10_casc_error_sine.png",
    "fig10_casc_error_steps.png",
    "fig11_casc_sliding_sine.png",
    "fig11_casc_sliding_steps.png",
    "fig12_casc_estimates_sine.png",
    "fig12_casc_estimates_steps.png",
    "fig13_world2.png",
]


def test_reproduce_quick_writes_figures_and_tables(tmp_path) -> None:
    res = subprocess.run(
        [sys.executable, "-m", "tubefly.cli", "reproduce", "--quick", "--out", str(tmp_path)],
        capture_output=True,
        text=True,
        timeout=900,
    )
    assert res.returncode == 0, res.stderr
    for name in FIGURES:
        path = tmp_path / name
        assert path.exists() and path.stat().st_size > 10_000, name
        assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    results = json.loads((tmp_path / "results.json").read_text())
    names = [row["run"] for row in results["rows"]]
    assert names == [
        "world1-pid-sine",
        "world1-casc-sine",
        "world1-pid-matched-sine",
        "world1-pid-steps",
        "world1-casc-steps",
        "world1-pid-matched-steps",
        "world2-casc-count",
        "world2-casc-fixed-tight",
    ]
    for row in results["rows"]:
        assert row["status"] in ("GOAL_REACHED", "COLLISION", "TIMEOUT", "OUT_OF_BOUNDS")
        assert row["paper"]
        if row["run"].startswith("world1-casc"):  # both baselines, side by side
            assert row["ratio_to_pid"] is not None and row["ratio_to_matched_pid"] is not None
    table = (tmp_path / "results.md").read_text()
    assert all(name in table for name in names)
    assert "| run |" in res.stdout  # the table is printed
