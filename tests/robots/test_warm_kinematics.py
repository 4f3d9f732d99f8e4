"""The local run's kinematics warm-up: the chain is built once, whoever asks first."""

import threading

from embodiswap.robots.robot import load_robot
from embodiswap.tasks.robot_io import robot_for, warm_kinematics


def test_warm_up_builds_the_chain_the_steps_then_use():
    thread = warm_kinematics("ur10_2f85")
    thread.join(timeout=120)
    assert not thread.is_alive()
    robot = robot_for("ur10_2f85")
    assert robot._chain is not None
    assert robot.chain is robot._chain  # the step finds it built, not a second one
    # and placement's reach and silhouette models, cached on the robot
    assert "_workspace" in robot.__dict__ and robot.__dict__.get("_silhouette_parts") is not None


def test_threads_asking_for_the_chain_at_once_get_one_chain():
    robot = load_robot("ur10_2f85")  # a fresh robot: no chain yet
    assert robot._chain is None
    got, start = [], threading.Barrier(3)

    def ask():
        start.wait()
        got.append(robot.chain)

    threads = [threading.Thread(target=ask) for _ in range(3)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(timeout=120)
    assert len(got) == 3 and all(c is got[0] for c in got)


def test_a_broken_robot_in_the_warm_up_is_left_to_the_step(tmp_path):
    thread = warm_kinematics(str(tmp_path / "missing.urdf"))
    thread.join(timeout=60)
    assert not thread.is_alive()  # no exception escaped the thread; the ik step will name the problem


def test_a_process_that_exits_while_warming_waits_for_the_warm_up_and_exits_cleanly():
    # a caller other than `embodiswap run` (which joins explicitly) that stops right away
    import subprocess
    import sys

    code = (
        "import atexit\n"
        "from embodiswap.tasks import robot_io\n"
        # registered first, so it runs after the join `warm_once` registers (atexit is LIFO)
        "atexit.register(lambda: print('warming at exit:', robot_io._WARMING['ur10_2f85'].is_alive()))\n"
        "robot_io.warm_once('ur10_2f85')\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=180)
    assert out.returncode == 0, out.stderr
    assert "Fatal Python error" not in out.stderr
    assert "warming at exit: False" in out.stdout
