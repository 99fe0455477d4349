"""benchmarks/sampler_cost.py's report-scale preset, its static-buffer (CUDA-graph) call and
the T_cond-against-image-tokens sweep, at sizes a CPU runs in seconds.

The graph capture itself needs a GPU; what is tested here is everything around it: the
static-buffer call that gets captured gives exactly the plain call's numbers, re-reads its
buffers on every call, and --cuda-graphs without CUDA stops with a clear error.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))

import model_cost
import pi05_shape
import sampler_cost
from static_call import (
    CudaGraphsUnavailable,
    Grid,
    StaticCall,
    copy_into,
    plain_call,
)

from rtvla.model.config import FlowModelConfig
from rtvla.plugins.factory import build_sampler

no_cuda = pytest.mark.skipif(torch.cuda.is_available(), reason="checks the no-CUDA error")


@pytest.fixture(autouse=True)
def one_thread():
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


def grids() -> dict[str, Grid]:
    return {
        "euler10": Grid.of(build_sampler("euler", {"steps": 10})),
        "two_stage": Grid.of(build_sampler("two_stage", {})),
    }


def tiny(dtype=torch.float32):
    model = pi05_shape.build("tiny", "cpu", dtype)
    inputs = pi05_shape.example_inputs(model.shape)
    noise = torch.randn(1, model.shape.horizon, model.shape.action_dim).to(dtype)
    return model, inputs, noise


@pytest.fixture(scope="module")
def full_on_meta():
    """pi0.5's full size on the meta device: shapes and counts, no memory, no arithmetic."""
    return pi05_shape.build("full", "meta")


def test_full_preset_has_pi05s_parameter_counts(full_on_meta):
    """Built on the meta device (no memory): SigLIP So400m ~0.4 B, Gemma 2B ~2.5 B with its
    257k embedding, the ~300 M expert (plus pi0.5's adaRMS modulation), 3.35 B in all."""
    counts = full_on_meta.parameter_counts()
    m = {k: v / 1e6 for k, v in counts.items()}
    assert 400 < m["vision"] < 430
    assert 2450 < m["prefix"] < 2550 and 520 < m["prefix_embedding"] < 530
    assert 300 < m["expert"] - m["expert_adarms"] < 330
    assert counts["total"] == counts["vision"] + counts["prefix"] + counts["expert"]
    s = pi05_shape.SIZES["full"]
    assert (s.views * s.image_tokens, s.prefix_tokens) == (768, 816)
    assert (s.horizon, s.action_dim) == (50, 32)
    work = (
        s.work()
    )  # ~2 FLOP per parameter per token: 2 x 2.0 B x 816 + 2 x 0.4 B x 768 + attention
    assert 3.8e12 < work["encode_flop"] < 4.2e12
    assert 3.1e10 < work["step_flop"] < 4.0e10  # 2 x 315 M x 50 + attention over 866 keys
    assert work["step_weight_bytes"] == pytest.approx(2 * counts["expert"], rel=0.01)


def test_the_full_size_call_runs_on_the_meta_device(full_on_meta):
    """Shapes at pi0.5's scale without the memory: encode's per-layer multi-query cache over
    816 prefix tokens, the expert's velocity and the static-buffer call for both samplers."""
    model = full_on_meta
    images = torch.empty(1, 3, 3, 224, 224, dtype=torch.uint8, device="meta")
    prompt = torch.empty(1, 48, dtype=torch.long, device="meta")
    cache = model.encode(images, prompt)
    assert len(cache) == 18 and all(k.shape == v.shape == (1, 1, 816, 256) for k, v in cache)
    noise = torch.empty(1, 50, 32, dtype=torch.bfloat16, device="meta")
    static = StaticCall(model, (images, prompt), noise, grids())
    for name in grids():
        out = static.call(name)
        assert out.shape == (1, 50, 32) and out.dtype == torch.bfloat16, name


def test_tiny_preset_runs_both_samplers_in_bf16():
    model, inputs, noise = tiny(torch.bfloat16)
    cache = model.encode(*inputs)
    assert len(cache) == model.shape.layers
    assert cache[0][0].shape == (1, model.shape.kv_heads, model.shape.prefix_tokens, 16)
    for name, grid in grids().items():
        out = plain_call(model, inputs, noise, grid)
        assert out.shape == noise.shape and out.dtype == torch.bfloat16, name
        assert torch.isfinite(out.float()).all() and not torch.equal(out, noise), name
    with pytest.raises(ValueError, match="images must be"):
        model.encode(inputs[0][:, :2], inputs[1])


def test_static_call_equals_the_plain_call_and_rereads_its_buffers():
    model, inputs, noise = tiny()
    static = StaticCall(model, inputs, noise, grids())
    other_inputs = pi05_shape.example_inputs(model.shape, seed=5)
    other_noise = torch.randn_like(noise)
    firsts = {}
    for name, grid in grids().items():
        got = static.call(name, inputs, noise).clone()
        assert torch.equal(got, plain_call(model, inputs, noise, grid)), name
        firsts[name] = got
    for name, grid in grids().items():  # new inputs and noise go through the buffers
        got = static.call(name, other_inputs, other_noise)
        assert torch.equal(got, plain_call(model, other_inputs, other_noise, grid)), name
        assert not torch.equal(got, firsts[name])
    assert static.grids["two_stage"].nfe == 2 and static.grids["euler10"].nfe == 10
    with pytest.raises(KeyError, match="no sampler 'euler5'"):
        static.call("euler5")


def test_the_graph_timing_path_runs_eagerly_on_static_buffers():
    """call_cost's graph path minus the capture: same numbers as the plain call, all timed."""
    model, inputs, noise = tiny()
    cost, diff = model_cost.call_cost(model, inputs, noise, grids(), 2, 0, mode="static")
    assert diff == 0.0
    assert cost.mode == "static" and set(cost.median) == {"T_cond", "T_step", *grids()}
    assert cost.median["euler10"] > cost.median["T_step"] > 0
    eager, none = model_cost.call_cost(model, inputs, noise, grids(), 2, 0)
    assert eager.mode == "eager" and none is None
    with pytest.raises(ValueError, match="mode 'graph' is not one of"):
        model_cost.call_cost(model, inputs, noise, grids(), 2, 0, mode="graph")


def test_copy_into_refuses_a_mismatched_tree():
    dst = [(torch.zeros(2, 3), torch.zeros(2))]
    with pytest.raises(ValueError, match=r"static buffer \(2, 3\) cannot take a tensor \(3, 3\)"):
        copy_into(dst, [(torch.zeros(3, 3), torch.zeros(2))])
    with pytest.raises(ValueError, match="1 items"):
        copy_into(dst, [])


@no_cuda
def test_cuda_graphs_without_cuda_is_a_clear_error(capsys):
    model, inputs, noise = tiny()
    static = StaticCall(model, inputs, noise, grids())
    with pytest.raises(CudaGraphsUnavailable, match=r"torch.cuda.is_available\(\) is False"):
        static.capture()
    assert not static.captured and static.encode.graph is None
    with pytest.raises(CudaGraphsUnavailable):
        model_cost.call_cost(model, inputs, noise, grids(), 1, 0, mode="cuda graphs")
    with pytest.raises(SystemExit) as e:
        sampler_cost.main(["--preset", "pi05", "--size", "tiny", "--cuda-graphs"])
    assert e.value.code == 2
    assert "--cuda-graphs: CUDA graphs need a CUDA GPU" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        sampler_cost.main(["--preset", "pi05", "--device", "cuda"])
    assert "--device cuda: torch.cuda.is_available() is False" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        sampler_cost.main(["--cuda-graphs"])
    assert "use it with --preset pi05" in capsys.readouterr().err


def test_preset_tiny_prints_the_table_beside_the_report(tmp_path, capsys):
    out = tmp_path / "cost.json"
    args = ["--preset", "pi05", "--size", "tiny", "--calls", "2", "--warmup", "0"]
    assert sampler_cost.main([*args, "--json", str(out)]) == 0
    text = capsys.readouterr().out
    assert "report (4090 D, JAX)" in text and "61.557" in text and "2.804x" in text
    assert "eager" in text and "total 0.2 M" in text
    data = json.loads(out.read_text())
    (row,) = data["rows_ms"]
    assert row["mode"] == "eager" and row["euler10"] > row["T_step"] > 0
    assert row["ratio"] == pytest.approx(row["euler10"] / row["two_stage"])


def test_fit_line_recovers_a_known_line_from_synthetic_timings():
    rng = np.random.default_rng(0)
    tokens = np.array([16, 48, 64, 128, 192, 256, 432, 768] * 3)
    t_cond = 1.5 + 0.02 * tokens + rng.normal(0, 0.05, tokens.shape)
    a, b, r2 = model_cost.fit_line(tokens, t_cond)
    assert a == pytest.approx(1.5, abs=0.05) and b == pytest.approx(0.02, rel=0.01)
    assert 0.999 < r2 <= 1
    assert model_cost.fit_line([0, 1, 2], [3, 5, 7]) == pytest.approx((3, 2, 1))
    _, _, r2_flat_noise = model_cost.fit_line(tokens, rng.normal(0, 1, tokens.shape))
    assert r2_flat_noise < 0.2
    with pytest.raises(ValueError, match="two distinct x"):
        model_cost.fit_line([5, 5], [1, 2])


def test_least_squares_splits_token_and_pixel_costs_and_refuses_collinear_features():
    """A keypoint encoder's T_cond grows with pixels (its conv trunk) and tokens apart."""
    rng = np.random.default_rng(1)
    tokens = rng.integers(16, 200, 30).astype(float)
    pixels = rng.integers(1_000, 50_000, 30).astype(float)
    t_cond = 2.0 + 0.03 * tokens + 4e-4 * pixels + rng.normal(0, 0.02, 30)
    (a, b, c), r2 = model_cost.least_squares([tokens, pixels], t_cond)
    assert (a, b, c) == pytest.approx((2.0, 0.03, 4e-4), rel=0.05)
    assert r2 > 0.999
    with pytest.raises(ValueError, match="collinear"):  # patches: pixels = 64 tokens
        model_cost.least_squares([tokens, 64 * tokens], t_cond)
    with pytest.raises(ValueError, match="needs more than 3 points"):  # an exact fit, no test
        model_cost.least_squares([[1, 2, 4], [1, 4, 16]], [1, 2, 3])


def test_sweep_axes_are_flow_config_fields_with_clear_errors():
    assert model_cost.parse_axis("cameras=1,3") == (
        "cameras",
        [["top"], ["top", "left_wrist", "right_wrist"]],
    )
    assert model_cost.parse_axis("cameras=top+front") == ("cameras", [["top", "front"]])
    assert model_cost.parse_axis("image_size=32,64") == ("image_size", [32, 64])
    with pytest.raises(ValueError, match="'pixels' is not a FlowModelConfig field"):
        model_cost.parse_axis("pixels=32")
    with pytest.raises(ValueError, match="not FIELD=V1,V2"):
        model_cost.parse_axis("image_size")
    base = FlowModelConfig(cameras=["top"])
    with pytest.raises(ValueError, match=r"sweep point .*'image_size': 30"):
        model_cost.sweep_configs(base, [("image_size", [30])])  # not a multiple of patch 8


def test_image_sweep_counts_tokens_and_times_the_state_only_model():
    base = FlowModelConfig(width=16, heads=2, prefix_layers=1, expert_layers=1, prompt_tokens=8)
    axes = [model_cost.parse_axis("cameras=1,2"), model_cost.parse_axis("image_size=16,32")]
    points, bare, own = model_cost.cond_sweep(base, axes, rounds=3, warmup=0, stat="min")
    assert own is None  # the base has no cameras: only the sweep and the state-only model
    assert [p.image_tokens for p in points] == [4, 16, 8, 32]  # cameras x (size / 8)^2
    assert [p.pixels for p in points] == [256, 1024, 512, 2048]
    assert all(p.t_step > 0 and p.call_ms(10) > p.call_ms(2) > p.t_cond for p in points)
    assert bare.image_tokens == 0 and bare.config.cameras == []
    assert all(p.p90 >= p.t_cond > 0 for p in [*points, bare])  # the min of the rounds
    assert all(p.t_cond <= p.p10 for p in points)
    with pytest.raises(ValueError, match="stat 'mean' is not one of"):
        model_cost.cond_sweep(base, axes, rounds=1, warmup=0, stat="mean")
    assert points[3].update == {"cameras": ["top", "left_wrist"], "image_size": 32}


def test_image_sweep_command_prints_the_fit(tmp_path, capsys):
    out = tmp_path / "sweep.json"
    args = ["--image-sweep", "--sweep", "cameras=1,2", "--sweep", "image_size=16,32"]
    args += ["--set", "width=16", "--set", "heads=2", "--set", "prefix_layers=1"]
    assert sampler_cost.main([*args, "--calls", "2", "--warmup", "0", "--json", str(out)]) == 0
    text = capsys.readouterr().out
    assert "fit T_cond = a + b * image_tokens" in text and "state-only model" in text
    data = json.loads(out.read_text())
    assert data["base"]["width"] == 16 and len(data["points"]) == 4 and "r2" in data["fit"]
    with pytest.raises(SystemExit):
        sampler_cost.main(["--image-sweep", "--sweep", "pixels=3"])
    assert "'pixels' is not a FlowModelConfig field" in capsys.readouterr().err


def test_image_sweep_costs_a_training_configs_model_beside_the_state_only_one(tmp_path, capsys):
    cfg = tmp_path / "train.yaml"
    cfg.write_text(
        "steps: 10\nmodel:\n  cameras: [top, left_wrist]\n  image_size: 32\n  width: 16\n"
        "  heads: 2\n  prefix_layers: 1\n  expert_layers: 1\n"
    )
    out = tmp_path / "sweep.json"
    args = ["--image-sweep", "--config", str(cfg), "--sweep", "image_size=16,32"]
    assert sampler_cost.main([*args, "--calls", "2", "--warmup", "0", "--json", str(out)]) == 0
    text = capsys.readouterr().out
    assert "base (the config)" in text and "the base config (32 image tokens)" in text
    assert "(ms, median;" in text
    data = json.loads(out.read_text())
    assert data["base_point"]["image_tokens"] == 32 and data["base_point"]["pixels"] == 2048
    assert [p["image_tokens"] for p in data["points"]] == [8, 32]
    cfg.write_text("model:\n  width: 15\n  heads: 2\n")
    with pytest.raises(SystemExit):
        sampler_cost.main(["--image-sweep", "--config", str(cfg)])
    assert "its model section is not a FlowModelConfig" in capsys.readouterr().err
