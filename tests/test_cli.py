"""The command-line jobs run end to end (short settings)."""

from uvms_gym.cli import main


def test_demo_writes_a_gif(tmp_path, capsys):
    assert main(["demo", "--seconds", "1", "--out", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "tip error [mm]" in out and "paper-planar" in out
    assert (tmp_path / "demo.gif").stat().st_size > 1000


def test_bench_reports_ratios(tmp_path):
    out = tmp_path / "bench.md"
    assert main(["bench", "--sizes", "1,8", "--seconds", "0.05", "--out", str(out)]) == 0
    text = out.read_text()
    assert "x Reacher-v5" in text and "| 8 | 2 |" in text and "Thread scaling" in text
