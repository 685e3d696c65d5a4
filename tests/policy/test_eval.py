"""Evaluation: the paper's end-of-chunk L1 against a hand-computed case; timing; ensembling."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from core.policy.configuration_act import ACTConfig
from core.policy.dataset import DemoArrays, chunk_indices
from core.policy.ensembling import TemporalEnsembler
from core.policy.evaluate import accuracy_metrics, chunk_l1, time_inference
from core.policy.modeling_act import ACTPolicy


def _constant_policy(mean: np.ndarray) -> ACTPolicy:
    """A real ACT whose head outputs 0 (normalised), so every prediction is the action mean."""
    cfg = ACTConfig.tiny("particles")
    policy = ACTPolicy(cfg)
    with torch.no_grad():
        policy.action_head.weight.zero_()
        policy.action_head.bias.zero_()
    policy.normalizer.set_stats(
        {
            "proprio": {"mean": np.zeros(16), "std": np.ones(16)},
            "action": {"mean": mean, "std": np.full(16, 2.0)},
            "particles": {"mean": np.zeros(3), "std": np.ones(3)},
        }
    )
    return policy.eval()


def test_end_of_chunk_l1_hand_computed():
    mean = np.zeros(16, np.float32)
    mean[0] = 0.5  # predicted left x = 0.5, everything else 0
    policy = _constant_policy(mean)
    # demo A: poses[t] = 0 except left x = t/100; demo B: all poses 0.002 -> known errors
    t = np.arange(25, dtype=np.float32)
    pa = np.zeros((25, 16), np.float32)
    pa[:, 0] = t / 100
    pb = np.full((25, 16), 0.002, np.float32)
    parts = np.zeros((25, 100, 3), np.float32)
    demos = [DemoArrays("a", "test", "r", pa, parts), DemoArrays("b", "test", "r", pb, parts)]
    m = accuracy_metrics(policy, demos, torch.device("cpu"))
    # chunk from t=0 ends at action[19] = poses[20]: left x = 0.20 for A
    err_a = abs(0.5 - 0.20) / 16
    err_b = (abs(0.5 - 0.002) + 15 * 0.002) / 16
    l1 = m["l1_end_of_chunk_1e-3"]
    assert l1["n"] == 2
    assert l1["mean"] == pytest.approx(1e3 * (err_a + err_b) / 2, rel=1e-5)
    assert l1["std"] == pytest.approx(1e3 * abs(err_a - err_b) / 2, rel=1e-5)
    # per-step curve: step i compares with poses[i+1]
    per_step_a = np.abs(0.5 - (np.arange(20) + 1) / 100) / 16
    expect_curve = (per_step_a + err_b) / 2 * 1e3
    np.testing.assert_allclose(m["l1_per_step_1e-3"], expect_curve, rtol=1e-5)
    # position-only metric in mm: left x error and 6 position dims
    pos_a = abs(0.5 - 0.20) / 6
    pos_b = (abs(0.5 - 0.002) + 5 * 0.002) / 6
    assert m["position_l1_end_of_chunk_mm"]["mean"] == pytest.approx(1e3 * (pos_a + pos_b) / 2)
    # every timestep whose chunk is not padded: t = 0..5 for 25-frame demos
    a = m["all_timesteps"]
    assert a["n_samples"] == 2 * 6
    end_a = [abs(0.5 - min(tt + 20, 24) / 100) / 16 for tt in range(6)]
    expect_all = np.array(end_a + [err_b] * 6)
    assert a["l1_end_of_chunk_1e-3"]["mean"] == pytest.approx(1e3 * expect_all.mean(), rel=1e-5)
    assert len(a["l1_end_of_chunk_by_t_1e-3"]) == 6


def test_chunk_semantics_and_l1():
    idx, pad = chunk_indices(5, 3, 4)
    assert idx.tolist() == [3, 4, 4, 4] and pad.tolist() == [False, False, True, True]
    pred = np.zeros((2, 3, 4))
    gt = np.ones((2, 3, 4))
    gt[1, 2] = 3.0
    np.testing.assert_allclose(chunk_l1(pred, gt), [[1, 1, 1], [1, 1, 3]])


def test_short_demo_is_refused():
    policy = _constant_policy(np.zeros(16, np.float32))
    short = DemoArrays(
        "s", "test", "r", np.zeros((10, 16), np.float32), np.zeros((10, 100, 3), np.float32)
    )
    with pytest.raises(ValueError, match="shorter than the chunk"):
        accuracy_metrics(policy, [short], torch.device("cpu"))


def test_time_inference_cpu():
    cfg = ACTConfig.tiny("particles")
    example = {"proprio": torch.zeros(1, 16), "particles": torch.zeros(1, 100, 3)}
    res = time_inference(
        lambda: ACTPolicy(cfg), example, torch.device("cpu"), "eager", n_warmup=2, n_iters=5
    )
    assert res.n_iters == 5 and res.mean_ms > 0 and res.peak_mb is None
    with pytest.raises(ValueError, match="CUDA"):
        time_inference(lambda: ACTPolicy(cfg), example, torch.device("cpu"), "graph")


def test_temporal_ensembling_weights():
    k = 3
    ens = TemporalEnsembler(k, m=0.01, quat_slices=())
    c0 = np.array([[0.0], [1.0], [2.0]])
    c1 = np.array([[10.0], [11.0], [12.0]])
    c2 = np.array([[20.0], [21.0], [22.0]])
    assert ens.update(c0)[0] == pytest.approx(0.0)
    w = np.exp(-0.01 * np.arange(2))
    assert ens.update(c1)[0] == pytest.approx((w[0] * 1.0 + w[1] * 10.0) / w.sum())
    w = np.exp(-0.01 * np.arange(3))
    assert ens.update(c2)[0] == pytest.approx((w @ [2.0, 11.0, 20.0]) / w.sum())
    # the oldest chunk (c0) no longer covers step 3
    c3 = np.array([[30.0], [31.0], [32.0]])
    assert ens.update(c3)[0] == pytest.approx((w @ [12.0, 21.0, 30.0]) / w.sum())


def test_ensembling_renormalises_quaternions():
    ens = TemporalEnsembler(2)
    a = np.zeros((2, 16))
    a[:, 6] = a[:, 14] = 1.0
    b = np.zeros((2, 16))
    b[:, 5] = b[:, 13] = 1.0
    ens.update(a)
    out = ens.update(b)
    assert np.linalg.norm(out[3:7]) == pytest.approx(1.0)
    assert np.linalg.norm(out[11:15]) == pytest.approx(1.0)
