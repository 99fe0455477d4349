"""Held-out figures of the method checkpoints, each beside the shipped default under the
same conditions: what `rtvla train` validates (flow-matching loss, plain sampled action MSE)
and each method's own mechanism with its sampler hooks on the recorded data.

    python checkpoints/methods/validate_methods.py [--dataset data/transfer_cube_default]

Held out: the last 10 episodes (as configs/train_*.yaml), 256 evenly spaced windows, one
noise seed; action MSE in normalized units. Mechanism columns (d = 5, about a 10-NFE call's
delay at 50 Hz):
- prefix d=5: prefix_inpaint with the recorded first 5 actions as Y, Euler-10, MSE on i >= 5;
- legato d=5 r=10: legato_anchor with A = the recorded chunk, Euler-5, MSE on i >= 5;
- vlash o=4: state = the commanded action a[t+3], target a[t+4 : t+4+H], Euler-10.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import torch
from rtvla_methods.objectives.vlash import offset_batch
from rtvla_methods.samplers.inpaint import PrefixInpaintHooks
from rtvla_methods.samplers.legato import LegatoAnchorHooks

from rtvla.flow.context import HookContext, TokenConditioning
from rtvla.interfaces.base import validate_params
from rtvla.model.checkpoint import load_checkpoint
from rtvla.plugins.factory import build_sampler
from rtvla.training.data import WindowSampler, open_dataset
from rtvla.training.evaluate import validation_loss

HERE = Path(__file__).resolve().parent
CHECKPOINTS = {
    "default (two-stage fine-tune)": HERE.parent / "default" / "transfer_cube_state.pt",
    "training_time_rtc": HERE / "training_time_rtc.pt",
    "legato": HERE / "legato.pt",
    "vlash": HERE / "vlash.pt",
}
D = 5


def masked_mse(pred, target, mask) -> tuple[float, float]:
    w = mask.to(pred.dtype).unsqueeze(-1)
    return float(((pred - target) ** 2 * w).sum()), float(w.sum() * pred.shape[-1])


def sample(model, batch, sampler, hook_cls=None, params=None, prefix=None, seed=0):
    with torch.no_grad():
        cache = model.encode(batch.prefix)
        cond = TokenConditioning(batch.actions.shape[1])
        hooks = None
        if hook_cls is not None:
            ctx = HookContext(prefix, None, D, 0, sampler.clip, cond)
            hooks = hook_cls(validate_params(hook_cls, params or {}, "hooks"), ctx)
        x1 = torch.randn(batch.actions.shape, generator=torch.Generator().manual_seed(seed))

        def v(x, t, s):
            return model.velocity(cache, x, cond.times(t, x), cond.times(s, x), cond.channel)

        return sampler.sample(v, x1, hooks)


def evaluate(path: Path, dataset: str) -> dict[str, float]:
    ckpt = load_checkpoint(path)
    model = ckpt.build_model("cpu")
    source = open_dataset(dataset, (), ckpt.state_features)
    n = source.num_episodes
    val = WindowSampler(
        source, list(range(n - 10, n)), ckpt.model_config, ckpt.normalizer, ckpt.state_features
    )
    val.future_ticks = 4
    batches = val.fixed_batches(256, 64)
    out = {"val_loss": validation_loss(model, batches, 1234)}
    e5, e10, two = (
        build_sampler(*s)
        for s in (("euler", {"steps": 5}), ("euler", {"steps": 10}), ("two_stage", {}))
    )
    sums: dict[str, list[float]] = {}

    def add(key, pair):
        acc = sums.setdefault(key, [0.0, 0.0])
        acc[0] += pair[0]
        acc[1] += pair[1]

    for i, b in enumerate(batches):
        a, m = b.actions, b.action_mask
        post = m & (torch.arange(a.shape[1]) >= D)
        for key, s in (("euler10", e10), ("euler5", e5), ("two_stage", two)):
            add(key, masked_mse(sample(model, b, s, seed=i), a, m))
        add(
            "prefix d=5",
            masked_mse(sample(model, b, e10, PrefixInpaintHooks, prefix=a, seed=i), a, post),
        )
        add(
            "legato d=5 r=10",
            masked_mse(
                sample(model, b, e5, LegatoAnchorHooks, {"ramp": 10}, prefix=a, seed=i), a, post
            ),
        )
        ob = offset_batch(b, torch.full((a.shape[0],), 4))
        add("vlash o=4", masked_mse(sample(model, ob, e10, seed=i), ob.actions, ob.action_mask))
    out.update({k: s / max(w, 1.0) for k, (s, w) in sums.items()})
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--dataset", default="data/transfer_cube_default")
    args = ap.parse_args()
    torch.set_num_threads(1)
    rows = {name: evaluate(p, args.dataset) for name, p in CHECKPOINTS.items() if p.exists()}
    keys = list(next(iter(rows.values())))
    print("| checkpoint | " + " | ".join(keys) + " |")
    print("|---" * (len(keys) + 1) + "|")
    for name, r in rows.items():
        print(f"| {name} | " + " | ".join(f"{r[k]:.4f}" for k in keys) + " |")


if __name__ == "__main__":
    main()
