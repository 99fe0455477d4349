"""The MuJoCo ALOHA bimanual robot (entry point `mujoco_aloha`), its tasks and experts.

Two 6-DoF ViperX arms with grippers (14-D actions and state), cameras `top`, `left_wrist`,
`right_wrist`, and the report's latency chain, in gym-aloha's scenes loaded with plain MuJoCo.

Modules, one job each:
- scene.py: find gym-aloha's assets, load/compile a scene, the 14-D joint layout and gripper map
- tasks.py: transfer_cube (three object conditions) and insertion; poses, prompts, 0-4 reward
- sim.py: physics stepped to a time, delayed commands, state history, reward and success
- latency.py: the latency chain (Table 1 defaults); cameras.py: frame timing and rendering
- realtime.py: the physics thread (real clock); render_worker.py: render subprocesses
- driver.py: the Robot plugin that ties them together
- ik.py, experts.py: damped-least-squares IK and the scripted experts' waypoint plans
- rollout.py: record episodes in virtual time (used by `rtvla collect` and the tests)

    rtvla run configs/sim_transfer_cube.yaml --no-status          # expert as the policy
    rtvla collect configs/collect_transfer_cube.yaml --episodes 100 --dry-run
    rtvla collect configs/collect_transfer_cube.yaml --episodes 50 --out data/tc
"""

from rtvla.robots.mujoco_aloha.driver import MujocoAlohaParams, MujocoAlohaRobot

__all__ = ["MujocoAlohaParams", "MujocoAlohaRobot"]
