"""Presets (docs/hyperparameters.md, "Presets"): named settings under the flags given beside them."""

from __future__ import annotations

import pytest

from rlfd.cli import main
from rlfd.config import ConfigError, PRESETS, make_config


def test_the_paper_preset_is_the_papers_mpbe_whatever_the_defaults():
    cfg = make_config("sgac", preset="paper")
    assert (cfg.mpbe_optimizer, cfg.sequences, cfg.model) == ("shooting", 10, "learned")
    assert make_config("sgac", preset="paper", mpbe_optimizer="cem").mpbe_optimizer == "cem"  # a flag wins
    assert make_config("td3", preset="paper") == make_config("td3")  # TD3 has no MPBE: nothing to set


def test_an_unknown_preset_is_refused_by_name():
    with pytest.raises(ConfigError, match="preset: must be one of paper"):
        make_config("sgac", preset="papr")
    assert set(PRESETS) == {"paper"}


def test_a_resume_keeps_to_the_runs_preset(tmp_path, capsys):
    run = tmp_path / "run"
    args = ["train", "--algo", "sgac", "--case", "1", "--seed", "0", "--out", str(run), "--quiet", "--backend", "twin"]
    assert main([*args, "--episodes", "1", "--preset", "paper", "--mpbe-optimizer", "mppi"]) == 0
    capsys.readouterr()
    assert main([*args, "--episodes", "2", "--resume", "--preset", "paper"]) == 2
    assert "differs in mpbe_optimizer" in capsys.readouterr().err


def test_the_python_api_takes_a_preset():
    import gymnasium as gym

    import rlfd  # noqa: F401  (registers USVBerthing-v0)
    from rlfd.api import SGAC

    env = gym.make("USVBerthing-v0", backend="twin")
    model = SGAC(env, preset="paper", sequences=12)
    assert (model.config.mpbe_optimizer, model.config.sequences, model.config.model) == ("shooting", 12, "learned")
    env.close()
