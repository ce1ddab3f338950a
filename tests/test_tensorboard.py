"""``berth train --tensorboard DIR`` writes the training and evaluation curves TensorBoard reads."""

from __future__ import annotations

from pathlib import Path

from rlfd.cli import main


def test_tensorboard_logs_every_episode_and_every_evaluation(tmp_path: Path) -> None:
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    logs = tmp_path / "tb"
    status = main(["train", "--algo", "td3", "--case", "1", "--episodes", "4", "--seed", "0", "--backend", "twin",
                   "--quiet", "--warmup-steps", "50", "--batch-size", "16", "--eval-every", "2",
                   "--out", str(tmp_path / "run"), "--tensorboard", str(logs)])
    assert status == 0
    assert [p.name for p in logs.iterdir()] == ["run_1"]  # one subfolder per run (rlfd.training.train.tensorboard_run)
    events = EventAccumulator(str(logs / "run_1"))
    events.Reload()
    tags = set(events.Tags()["scalars"])
    assert {"train/return", "train/success", "train/final_distance", "train/lambda", "eval/return"} <= tags
    assert [e.step for e in events.Scalars("train/return")] == [1, 2, 3, 4]
    assert [e.step for e in events.Scalars("eval/return")] == [2, 4]
    metrics = (tmp_path / "run" / "metrics.csv").read_text().splitlines()[1:]
    assert [round(e.value, 3) for e in events.Scalars("train/return")] == [round(float(r.split(",")[2]), 3) for r in metrics]
