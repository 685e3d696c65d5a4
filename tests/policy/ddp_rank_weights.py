"""torchrun entry of test_ddp: `python -m core.policy.train ARGS`, then each rank saves the
weights it ended with to OUT/rank<R>.safetensors, so the test can compare the ranks itself."""

from __future__ import annotations

import os
import sys

from safetensors.torch import save_file

import core.policy.train as train_module
from core.policy.modeling_act import ACTPolicy

built: list[ACTPolicy] = []


class _Kept(ACTPolicy):
    """The real policy; only remembered, so its final weights can be saved on every rank."""

    def __init__(self, *args, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        built.append(self)


if __name__ == "__main__":
    train_module.ACTPolicy = _Kept
    args = sys.argv[1:]
    train_module.main(args)
    out = args[args.index("--out") + 1]
    (model,) = built
    state = {k: v.detach().cpu().contiguous() for k, v in model.state_dict().items()}
    save_file(state, os.path.join(out, f"rank{os.environ['RANK']}.safetensors"))
