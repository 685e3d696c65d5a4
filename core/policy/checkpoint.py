"""Policy checkpoints: safetensors weights (+ the config in their metadata) and a JSON config.

Only safetensors is read back (no pickle). Loading weights into a policy of another config
raises `CheckpointMismatchError` naming the file and the fields or tensors that differ.
The optimiser state for resuming is flattened into safetensors too.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import torch

from core.policy.configuration_act import ACTConfig, ConfigError


class CheckpointMismatchError(ValueError):
    """A checkpoint does not fit the policy/config it is loaded into."""


def _atomic_bytes(path: Path, data: bytes) -> None:
    from core.data.atomic import atomic_write_bytes

    atomic_write_bytes(path, data)


def save_weights(path: str | Path, model: torch.nn.Module, config: ACTConfig) -> None:
    """Write the model's state dict (float32 on CPU) with the config JSON in the metadata."""
    from safetensors.torch import save

    state = {k: v.detach().to("cpu").contiguous() for k, v in model.state_dict().items()}
    _atomic_bytes(Path(path), save(state, metadata={"act_config": config.to_json()}))


def read_weights(path: str | Path) -> tuple[dict[str, torch.Tensor], ACTConfig | None]:
    """Tensors and the config stored with them (None when the file has none)."""
    from safetensors import safe_open
    from safetensors.torch import load_file

    p = Path(path)
    if not p.is_file():
        raise FileNotFoundError(f"{p}: checkpoint not found")
    try:
        with safe_open(str(p), framework="pt") as f:
            meta = f.metadata() or {}
        tensors = load_file(str(p))
    except Exception as exc:  # safetensors raises its own error types
        raise CheckpointMismatchError(f"{p}: not a readable safetensors file ({exc})") from None
    cfg = None
    if "act_config" in meta:
        try:
            cfg = ACTConfig.from_json(meta["act_config"], source=f"{p} (metadata)")
        except ConfigError as exc:
            raise CheckpointMismatchError(str(exc)) from None
    return tensors, cfg


def load_weights(path: str | Path, model: torch.nn.Module, config: ACTConfig) -> None:
    """Load weights into `model` built from `config`; clear error if they belong elsewhere."""
    tensors, saved_cfg = read_weights(path)
    if saved_cfg is not None:
        diff = config.diff(saved_cfg)
        if diff:
            parts = ", ".join(
                f"{k}: config {a!r} vs checkpoint {b!r}" for k, (a, b) in diff.items()
            )
            raise CheckpointMismatchError(f"{path}: checkpoint is from another config ({parts})")
    own = model.state_dict()
    missing = sorted(set(own) - set(tensors))
    unexpected = sorted(set(tensors) - set(own))
    shapes = [k for k in own if k in tensors and tuple(own[k].shape) != tuple(tensors[k].shape)]
    if missing or unexpected or shapes:
        raise CheckpointMismatchError(
            f"{path}: does not fit this policy (missing {missing[:5]}, unexpected "
            f"{unexpected[:5]}, shape mismatch {shapes[:5]})"
        )
    model.load_state_dict(tensors, strict=True)


def save_optimizer(path: str | Path, optimizer: torch.optim.Optimizer, extra: dict) -> None:
    """Flatten an optimiser's state (tensors per parameter) + `extra` JSON into safetensors."""
    from safetensors.torch import save

    sd = optimizer.state_dict()
    tensors: dict[str, torch.Tensor] = {}
    scalars: dict[str, Any] = {}
    for pid, st in sd["state"].items():
        for name, value in st.items():
            if torch.is_tensor(value):
                tensors[f"state.{pid}.{name}"] = value.detach().to("cpu").contiguous()
            else:
                scalars[f"{pid}.{name}"] = value
    for key, value in extra.get("tensors", {}).items():
        tensors[f"extra.{key}"] = value.detach().to("cpu").contiguous()
    meta = {
        "param_groups": json.dumps(sd["param_groups"]),
        "scalars": json.dumps(scalars),
        "extra": json.dumps(extra.get("json", {})),
    }
    _atomic_bytes(Path(path), save(tensors, metadata=meta))


def load_optimizer(
    path: str | Path, optimizer: torch.optim.Optimizer
) -> tuple[dict, dict[str, torch.Tensor]]:
    """Restore an optimiser saved by `save_optimizer`; returns (extra JSON, extra tensors)."""
    from safetensors import safe_open
    from safetensors.torch import load_file

    p = Path(path)
    with safe_open(str(p), framework="pt") as f:
        meta = f.metadata() or {}
    tensors = load_file(str(p))
    state: dict[int, dict[str, Any]] = {}
    for key, value in tensors.items():
        if key.startswith("state."):
            _, pid, name = key.split(".", 2)
            state.setdefault(int(pid), {})[name] = value
    for key, value in json.loads(meta.get("scalars", "{}")).items():
        pid, name = key.split(".", 1)
        state.setdefault(int(pid), {})[name] = value
    groups = json.loads(meta["param_groups"])
    if len(groups) != len(optimizer.param_groups) or any(
        len(a["params"]) != len(b["params"])
        for a, b in zip(groups, optimizer.param_groups, strict=True)
    ):
        raise CheckpointMismatchError(f"{p}: optimiser state is for other parameters")
    optimizer.load_state_dict({"state": state, "param_groups": groups})
    extra_t = {k[len("extra.") :]: v for k, v in tensors.items() if k.startswith("extra.")}
    return json.loads(meta.get("extra", "{}")), extra_t
