"""Training defaults have one source: TrainOptions and ACTConfig. `ropetwin train` (Typer) and
`python -m core.policy.train` (argparse) read theirs from the dataclasses."""

from __future__ import annotations

import dataclasses

import typer.main

from app.cli import app
from core.policy.configuration_act import ACTConfig
from core.policy.configuration_train import TrainOptions
from core.policy.train import parse_args

# Typer option name -> TrainOptions field it fills
CLI_FIELDS = {
    "steps": "steps",
    "batch_size": "batch_size",
    "device": "device",
    "seed": "seed",
    "eval_every": "eval_every",
    "time_limit": "time_limit_s",
    "amp": "amp",
    "resume": "resume",
    "series": "series",
}


def test_argparse_defaults_are_the_dataclasses() -> None:
    source, out, config, opts = parse_args(["data", "--out", "run"])
    assert (source, out) == ("data", "run")
    assert opts == TrainOptions()
    assert config == ACTConfig(frozen_backbone_bn=False)


def test_typer_defaults_are_the_dataclasses() -> None:
    command = typer.main.get_command(app).commands["train"]
    defaults = {p.name: p.default for p in command.params}
    want = TrainOptions()
    for option, name in CLI_FIELDS.items():
        assert defaults[option] == getattr(want, name), option
    assert defaults["variant"] == ACTConfig().variant


def test_changed_dataclass_defaults_reach_argparse(monkeypatch) -> None:
    import core.policy.train as train_mod

    @dataclasses.dataclass
    class Longer(TrainOptions):
        steps: int = 7

    monkeypatch.setattr(train_mod, "TrainOptions", Longer)
    _, _, _, opts = parse_args(["data", "--out", "run"])
    assert opts.steps == 7
