"""Batch-1 inference through one captured CUDA graph (static input/output buffers).

ACT at batch 1 is bound by kernel-launch overhead (docs/DESIGN.md); replaying a captured graph
removes it. `ACTPolicy.predict` is written for capture: no CPU tensors, static shapes.
"""

from __future__ import annotations

import torch

from core.policy.modeling_act import ACTPolicy


class GraphedPredictor:
    """Captures `policy.predict` for fixed input shapes; call with tensors of those shapes."""

    def __init__(self, policy: ACTPolicy, example: dict[str, torch.Tensor], warmup: int = 3):
        if not all(t.is_cuda for t in example.values()):
            raise ValueError("CUDA graph capture needs inputs on a CUDA device")
        self.policy = policy.eval()
        self.static_in = {k: v.clone() for k, v in example.items()}
        stream = torch.cuda.Stream()
        stream.wait_stream(torch.cuda.current_stream())
        with torch.no_grad(), torch.cuda.stream(stream):
            for _ in range(warmup):
                self.policy.predict(**self.static_in)
        torch.cuda.current_stream().wait_stream(stream)
        self.graph = torch.cuda.CUDAGraph()
        with torch.no_grad(), torch.cuda.graph(self.graph):
            self.static_out = self.policy.predict(**self.static_in)

    def __call__(self, **inputs: torch.Tensor) -> torch.Tensor:
        for k, v in inputs.items():
            self.static_in[k].copy_(v, non_blocking=True)
        self.graph.replay()
        return self.static_out
