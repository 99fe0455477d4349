"""The latency chain of the simulated robot; defaults are the report's Table 1 measurements."""

from __future__ import annotations

from pydantic import BaseModel, ConfigDict, Field

from rtvla.robots.delays import DelaySpec, normal, off


class LatencyChain(BaseModel):
    """Each component is `fixed`, `normal` (mean +- std, truncated at 0) or `off`.

    camera_offset: camera timestamp minus true acquisition time; camera_readout: host receipt
    minus camera timestamp; proprio: how old the joint state the host sees is; command: from
    publication of a command until the sim's actuators take it as their setpoint.

    `command` is a pure transport delay. gym-aloha's position servos then track the setpoint
    with their own dynamics: phase lag at 1 Hz, 0.1 rad, commands every physics step
    (`python benchmarks/servo_lag.py`): waist 114 ms, shoulder 69, elbow 33.5, forearm roll
    23, wrist angle 40, wrist rotate 8.5 (waist and shoulder: 126 / 87 ms at 0.05 rad, 40 / 24
    at 0.3 rad: friction loss); commands at 50 Hz add 9 ms (the hold). The report's 15.3 ms
    was measured on the real arm, servo included, so the simulated arm responds later than
    the real one by about that servo lag.

    Each delay is a process in time (`rtvla.robots.delays.DelayProcess`): its distribution is
    the spec's at any sampling rate and a stream never overtakes itself.
    """

    model_config = ConfigDict(extra="forbid")

    camera_offset: DelaySpec = Field(default_factory=lambda: normal(17.7, 1.8))
    camera_readout: DelaySpec = Field(default_factory=lambda: normal(32.8, 3.3))
    proprio: DelaySpec = Field(default_factory=lambda: normal(26.4, 6.2))
    command: DelaySpec = Field(default_factory=lambda: normal(15.3, 5.4))

    @classmethod
    def all_off(cls) -> LatencyChain:
        return cls(camera_offset=off(), camera_readout=off(), proprio=off(), command=off())
