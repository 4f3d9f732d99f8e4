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
