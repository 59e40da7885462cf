"""The command-line jobs run end to end (short settings)."""

from uvms_gym.cli import main


def test_demo_compares_and_writes_a_gif(tmp_path, capsys):
    assert main(["demo", "--episodes", "4", "--seconds", "1", "--out", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "tip error [mm]" in out and "paper-planar" in out
    assert "| `smc` |" in out and "Paired against `smc`" in out
    assert (tmp_path / "demo.gif").stat().st_size > 1000
    assert (tmp_path / "compare" / "compare.json").is_file()
    assert (tmp_path / "compare" / "energy_vs_tracking.png").is_file()


def test_bench_reports_ratios(tmp_path):
    out = tmp_path / "bench.md"
    args = ["bench", "--sizes", "1,8", "--mode-sizes", "8", "--seconds", "0.05"]
    assert main([*args, "--out", str(out)]) == 0
    text = out.read_text()
    assert "x Reacher-v5" in text and "| 8 | 2 |" in text and "Thread scaling" in text
    # Every action mode beside torque mode, as a cost ratio.
    assert "| UVMS-v0 | residual | 8 | 1 |" in text and "| UVMS-v0 | nullspace | 8 | 2 |" in text
