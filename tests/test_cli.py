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


def test_ppo_vs_smc_baseline_runs(tmp_path):
    import importlib.util
    import pathlib

    path = pathlib.Path(__file__).parents[1] / "baselines" / "ppo_vs_smc.py"
    spec = importlib.util.spec_from_file_location("ppo_vs_smc", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    out = tmp_path / "cmp.md"
    args = mod.parser().parse_args(
        ["--timesteps", "512", "--num-envs", "2", "--eval-episodes", "2"]
        + ["--episode-seconds", "0.4", "--out", str(out)]
    )
    text = mod.run(args)
    assert "| paper SMC |" in text and "| PPO (residual, 512 steps) |" in text
    assert out.read_text() == text
