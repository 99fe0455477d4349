"""Every command README.md shows runs on a fresh clone (the tracked files only: no data/, no
training outputs), or fails naming the one command that makes what it lacks.

Each command found in README.md is classified below; a command added to README.md without a
classification fails `test_every_readme_command_is_classified`. Commands are shortened where
they only repeat work (one episode instead of 150) and never open the status port (tests run
side by side); long training and benchmarks are listed with the reason they are not run.
"""

from __future__ import annotations

import json
import re
import shlex
import shutil
import subprocess
from pathlib import Path

import pytest
import structlog

from rtvla.cli.main import main

REPO = Path(__file__).resolve().parents[1]

# command as README.md writes it -> None (run it) or why it is not run here
NOT_RUN = {
    'python -c "import torch" 2>/dev/null || pip install torch==2.13.0': "installation",
    'pip install -e ".[dev]" -e ./plugins/rtvla-example': "installation",
    "python -m pytest -q": "the test suite itself",
    "rtvla serve configs/serve_aloha.yaml": "a server, runs until stopped (tests/test_serve.py)",
    "rtvla serve configs/serve_state.yaml --shm state": "a server (tests/test_remote.py)",
    "rtvla run configs/run_remote.yaml --set policy.params.url=ws://127.0.0.1:8000": (
        "needs a running rtvla serve (tests/test_remote.py runs it against one)"
    ),
    "rtvla eval configs/methods/eval_table.yaml --no-figures": "the methods evaluation (long)",
    "python benchmarks/methods_table.py runs/eval/methods_table": "reads that evaluation's output",
    "rtvla train configs/train_multimodal_insertion.yaml": "training (minutes)",
    "rtvla offline configs/offline_multimodal_insertion.yaml": (
        "needs the multimodal checkpoint (tests/test_offline_multimodal.py runs the analyses)"
    ),
    "python benchmarks/two_stage_multimodal.py": "a benchmark that collects and trains",
    "python benchmarks/two_stage_multimodal.py --episodes 60 --val-episodes 8 --steps 5000 "
    "--finetune-steps 2500 --out runs/two_stage_multimodal_long": (
        "the measured run (65 min; tests/test_offline_multimodal.py runs its analyses)"
    ),
    "python benchmarks/closed_loop_success.py --config configs/demo_multimodal_insertion.yaml "
    "--checkpoint runs/two_stage_multimodal_long/ts_finetune/model.pt --conditions default "
    "--samplers two_stage euler10 euler2 --jobs 1": (
        "needs that run's checkpoint; 150 closed-loop episodes"
    ),
    "python benchmarks/sampler_cost.py --checkpoint "
    "runs/two_stage_multimodal_long/ts_finetune/model.pt --threads 1 --calls 200": (
        "needs that run's checkpoint (tests/test_sampler_cost.py runs the benchmark)"
    ),
    # the evaluation section (tests/test_eval_harness.py runs tiny evals end to end)
    "rtvla eval configs/eval_paper.yaml": "the full comparison (270 trials, ~10 min)",
    "rtvla eval configs/eval_cameras.yaml": "200 camera trials (~20 min; test_eval_harness: tiny)",
    "rtvla eval configs/eval_paper.yaml --set trials=1": "27 trials (test_eval_harness: tiny)",
    "rtvla eval configs/eval_paper.yaml --out runs/eval/eval_paper_timing --no-figures": (
        "the full comparison (270 trials, ~10 min)"
    ),
    "rtvla eval configs/eval_stress.yaml": "270 trials (~10 min)",
    "rtvla eval CONFIG --backend ray --ray-address HOST:6379": (
        "needs a Ray cluster (test_eval_harness starts a local one, slow)"
    ),
    "rtvla report RUN_DIR": "needs a run directory (tests/test_report.py)",
    "rtvla calibrate configs/calibrate.yaml": "minutes (tests/test_calibration.py, slow)",
    # benchmarks/sampler_cost.py at the report's scale and its image sweep
    "python benchmarks/sampler_cost.py --preset pi05 --device cuda --cuda-graphs": (
        "needs a GPU (tests/test_sampler_cost.py runs the tiny size and the no-CUDA error)"
    ),
    "python benchmarks/sampler_cost.py --preset pi05 --size tiny --calls 5": (
        "a benchmark (tests/test_sampler_cost.py runs it with 2 calls)"
    ),
    "python benchmarks/sampler_cost.py --image-sweep --threads 1 --calls 30 --stat p10": (
        "a benchmark, ~20 s (tests/test_sampler_cost.py runs a small sweep)"
    ),
    "python benchmarks/sampler_cost.py --image-sweep --threads 1 --calls 30 --stat p10 --config "
    "configs/train_cameras_transfer_cube_token.yaml "
    "--sweep cameras=1,2,3 --sweep keypoints=8,16,32,64": (
        "a benchmark, ~10 s (tests/test_sampler_cost.py runs --config on a small training config)"
    ),
}
FAST = {
    "rtvla run configs/demo_kinematic.yaml",
    "rtvla run configs/demo_kinematic.yaml --set rates.publish_hz=200 --set strategy.name=sync "
    "--duration 5",
    "rtvla config configs/demo.yaml",
    "rtvla plugins",
    "rtvla collect configs/collect_transfer_cube.yaml --episodes 100 --dry-run",
    "rtvla collect configs/collect_default.yaml --episodes 300 --out data/transfer_cube_default",
    "rtvla collect configs/collect_multimodal_insertion.yaml --episodes 100 --dry-run",
    "rtvla collect configs/collect_multimodal_insertion.yaml --episodes 200 "
    "--out data/insertion_multimodal",
}
# method runs (their success is the methods table's business): they run, without errors
METHOD_RUNS = {
    "rtvla run configs/methods/temporal_smoothing.yaml",
    "rtvla run configs/methods/rtc.yaml --episodes 30 --set seed=1000 --no-status",
}
SLOW = {
    "rtvla run configs/demo.yaml",
    "rtvla run configs/demo.yaml --episodes 150 --set seed=1000 --no-status",
    "rtvla run configs/demo.yaml --clock real",
    "rtvla run configs/sim_transfer_cube.yaml --no-status",
    "rtvla collect configs/collect_transfer_cube.yaml --episodes 50 --out data/transfer_cube",
}
# on a fresh clone these lack data: they must fail naming the command that makes it
NEEDS_DATA = {
    "rtvla offline configs/offline_transfer_cube.yaml": (
        "rtvla collect configs/collect_default.yaml --episodes 300 --out data/transfer_cube_default"
    ),
}


def readme_commands() -> list[str]:
    """Commands of the ```bash blocks, and inline `rtvla ... configs/...` ones with their
    [optional] parts left out."""
    text = (REPO / "README.md").read_text()
    found = []
    for block in re.findall(r"```bash\n(.*?)```", text, re.S):
        for line in block.splitlines():
            line = re.split(r"\s+#\s", line.strip())[0].strip()
            if line and not line.startswith("#"):
                found.append(line)
    for inline in re.findall(r"`(rtvla [^`]*configs/[^`]*)`", text):
        cmd = re.sub(r"\s*\[[^\]]*\]", "", inline).strip()
        if not re.search(r"[A-Z]{3,}", cmd):  # a usage line with placeholders (CONFIG, DIR)
            found.append(cmd)
    return list(dict.fromkeys(found))


def shortened(cmd: str) -> list[str]:
    """argv for `main`: at most one episode (three for the dry run: one per condition), no
    status server, no progress bar."""
    argv = shlex.split(cmd)[1:]
    if "--episodes" in argv:
        argv[argv.index("--episodes") + 1] = "1"
    if argv[0] == "run":
        if "--no-status" not in argv:
            argv.append("--no-status")
        if "--clock" in argv and "--episodes" not in argv:
            argv += ["--episodes", "1"]
    if argv[0] == "collect":
        argv.append("--no-progress")
    return argv


@pytest.fixture(scope="module")
def fresh(tmp_path_factory) -> Path:
    """The tracked files of this working tree, as a clone would have them."""
    root = tmp_path_factory.mktemp("fresh")
    files = subprocess.run(
        ["git", "ls-files", "-z"], cwd=REPO, capture_output=True, check=True
    ).stdout.decode()
    for rel in filter(None, files.split("\0")):
        src = REPO / rel
        if src.is_file():
            (root / rel).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(src, root / rel)
    return root


@pytest.fixture
def in_fresh(fresh, monkeypatch):
    monkeypatch.chdir(fresh)
    yield fresh
    structlog.reset_defaults()
    shutil.rmtree(fresh / "data", ignore_errors=True)  # each test starts from a fresh clone


def test_every_readme_command_is_classified():
    known = set(NOT_RUN) | FAST | SLOW | METHOD_RUNS | set(NEEDS_DATA)
    unknown = [c for c in readme_commands() if c not in known]
    assert not unknown, f"README commands this test does not run or classify: {unknown}"
    assert set(NEEDS_DATA) <= set(readme_commands())


@pytest.mark.parametrize("cmd", sorted(FAST))
def test_fast_readme_command_runs_on_a_fresh_clone(in_fresh, cmd, capsys):
    code = main(shortened(cmd))
    out = capsys.readouterr()
    assert code == 0, out.err[-2000:]
    if cmd.startswith("rtvla run"):
        assert "errors 0" in out.out


@pytest.mark.parametrize("cmd", sorted(NEEDS_DATA))
def test_readme_command_needing_data_names_the_command_that_makes_it(in_fresh, cmd, capsys):
    assert main(shortened(cmd)) == 2
    err = capsys.readouterr().err
    assert NEEDS_DATA[cmd] in err, err
    recipe = shlex.split(NEEDS_DATA[cmd])[1:]  # and that command is valid as named
    recipe[recipe.index("--episodes") + 1] = "1"
    assert main([*recipe, "--dry-run", "--no-progress"]) == 0


def test_train_configs_name_the_command_that_makes_what_they_lack(in_fresh, capsys):
    assert main(["train", "configs/train_default.yaml"]) == 2
    assert (
        "make the dataset with: rtvla collect configs/collect_default.yaml --episodes 300 "
        "--out data/transfer_cube_default" in capsys.readouterr().err
    )
    # with its data there, phase 2 lacks phase 1's checkpoint
    import numpy as np

    from rtvla.datasets import LeRobotWriter

    w = LeRobotWriter(
        "data/transfer_cube_default",
        fps=50,
        features={
            "observation.state": (14,),
            "observation.environment_state": (7,),
            "action": (14,),
        },
    )
    rng = np.random.default_rng(0)
    for _ in range(12):
        w.add_episode(
            {
                k: rng.normal(0, 1, (5, n)).astype(np.float32)
                for k, n in (
                    ("observation.state", 14),
                    ("observation.environment_state", 7),
                    ("action", 14),
                )
            },
            task="pick",
        )
    w.finalize()
    try:
        assert main(["train", "configs/train_default_finetune.yaml", "--no-progress"]) == 2
    finally:
        shutil.rmtree("data")
    err = capsys.readouterr().err
    assert "runs/train_default/model.pt" in err
    assert "make the checkpoint with: rtvla train configs/train_default.yaml" in err, err


@pytest.mark.slow
@pytest.mark.parametrize("cmd", sorted(SLOW))
def test_slow_readme_command_runs_on_a_fresh_clone(in_fresh, cmd, capsys):
    code = main(shortened(cmd))
    out = capsys.readouterr()
    assert code == 0, out.err[-2000:]
    if cmd.startswith("rtvla run"):
        assert "errors 0" in out.out and ("success 1/1" in out.out or "success 3/3" in out.out)
        if "--clock real" in cmd:  # the robot's real-time figures reach the run summary
            run_dir = re.search(r"trace: (\S+)", out.out).group(1)
            counters = json.loads((Path(run_dir) / "summary.json").read_text())["counters"]
            for key in ("robot_physics_lag_p99_us", "robot_render_late", "robot_frames_skipped"):
                assert key in counters, counters


@pytest.mark.slow
@pytest.mark.parametrize("cmd", sorted(METHOD_RUNS))
def test_readme_method_run_runs_on_a_fresh_clone(in_fresh, cmd, capsys):
    code = main(shortened(cmd))
    out = capsys.readouterr()
    assert code == 0, out.err[-2000:]
    assert "errors 0" in out.out
