"""The MuJoCo ALOHA bimanual robot driver (entry point `mujoco_aloha`), its tasks and experts."""

from rtvla.robots.mujoco_aloha.driver import MujocoAlohaParams, MujocoAlohaRobot

__all__ = ["MujocoAlohaParams", "MujocoAlohaRobot"]
