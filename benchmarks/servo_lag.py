"""Phase lag of the simulated ALOHA's position servos at 1 Hz, per joint.

The command link's delay (`latency.command`) is transport only; gym-aloha's position
actuators then track the setpoint with dynamics of their own. This drives one arm joint at a
time with a 1 Hz sinusoid of a given amplitude around the start pose (the other joints
held), latency chain off, commands every physics step (500 Hz: no zero-order hold) or at
50 Hz, and fits
q(t) = a sin(wt) + b cos(wt) + c to 4 s of the joint's motion after 2 s of settling: the
lag is the phase difference over w. Virtual time: the figures are exact for the sim.

    python benchmarks/servo_lag.py [--hz 500 50] [--amp 0.05 0.1 0.3] [--freq 1.0]

The waist and shoulder lags depend strongly on the amplitude (their joints' friction loss,
50 and 60 N m, is large next to their servo force at small errors: Coulomb-like, it delays a
small motion more), the others' not at all.
"""

from __future__ import annotations

import argparse

import numpy as np

from rtvla.clock.virtual import VirtualClock
from rtvla.interfaces.robot import RobotContext
from rtvla.robots.mujoco_aloha import MujocoAlohaParams, MujocoAlohaRobot
from rtvla.robots.mujoco_aloha.latency import LatencyChain
from rtvla.robots.mujoco_aloha.scene import START_ACTION

JOINTS = ["waist", "shoulder", "elbow", "forearm_roll", "wrist_angle", "wrist_rotate"]


def phase_lag_ms(t: np.ndarray, q: np.ndarray, freq: float) -> tuple[float, float]:
    """(lag ms, amplitude) of q relative to sin(2 pi f t)."""
    w = 2 * np.pi * freq
    basis = np.stack([np.sin(w * t), np.cos(w * t), np.ones_like(t)], axis=1)
    (a, b, _), *_ = np.linalg.lstsq(basis, q, rcond=None)
    # a sin + b cos = A sin(wt + phi): phi = atan2(b, a); the lag is -phi / w
    return float(-np.arctan2(b, a) / w * 1000.0), float(np.hypot(a, b))


def measure(joint: int, hz: float, freq: float, amp: float = 0.1) -> tuple[float, float]:
    params = MujocoAlohaParams(
        cameras=[], latency=LatencyChain.all_off(), history_s=12.0, time_limit_s=60
    )
    clock = VirtualClock()
    robot = MujocoAlohaRobot(params, RobotContext(clock, 0))
    settle, span = 2.0, 4.0

    async def run():
        await robot.reset(0, 0)
        t0 = clock.now()
        timer = clock.timer()
        for k in range(int((settle + span) * hz) + 1):
            t = k / hz
            await timer.wait_until(t0 + t)
            a = START_ACTION.copy()
            a[joint] += amp * np.sin(2 * np.pi * freq * t)
            robot.command(a, clock.now())
        robot.episode_status()  # advance the lazy physics to now
        timer.close()

    clock.run(run)
    core = robot.core
    steps = np.arange(int(settle / core.dt), core.steps + 1)
    q = np.array([core.layout.state_from_qpos(core.qpos_at_step(n))[joint] for n in steps])
    return phase_lag_ms(steps * core.dt, q - START_ACTION[joint], freq)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--hz", type=float, nargs="+", default=[500.0, 50.0])
    ap.add_argument("--amp", type=float, nargs="+", default=[0.05, 0.1, 0.3], help="rad")
    ap.add_argument("--freq", type=float, default=1.0)
    args = ap.parse_args()
    print(f"servo phase lag at {args.freq:g} Hz, left arm, latency chain off: ms (gain)")
    cols = [(hz, amp) for hz in args.hz for amp in args.amp]
    print(f"  {'joint':<14}" + "".join(f"{f'{hz:g} Hz, {amp:g} rad':>18}" for hz, amp in cols))
    for j, name in enumerate(JOINTS):
        cells = []
        for hz, amp in cols:
            lag, a = measure(j, hz, args.freq, amp)
            cells.append(f"{lag:8.1f} ({a / amp:.2f})")
        print(f"  {name:<14}" + "".join(f"{c:>18}" for c in cells))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
