"""The numpy product-of-exponentials chain IK uses matches pytorch-kinematics (poses, Jacobians)
and is several times faster per call on one configuration, which is how IK calls it."""

import time

import numpy as np
import pytest
import torch

from embodiswap.robots.ik import NumpyChain, pose_error


@pytest.mark.parametrize("name", ["ur10_2f85", "panda"])
def test_numpy_chain_matches_pytorch_kinematics(robots, name):
    robot = robots(name)
    chain = NumpyChain(robot)
    q = robot.sample_joints(40, np.random.default_rng(3))
    T_pk = robot.fk(q)
    with torch.no_grad():
        J_pk = robot.chain.jacobian(torch.from_numpy(q)).numpy()
    T, J = chain.fk_jacobian(q)
    np.testing.assert_allclose(chain.fk(q), T_pk, atol=1e-12)
    np.testing.assert_allclose(T, T_pk, atol=1e-12)
    np.testing.assert_allclose(J, J_pk, atol=1e-12)
    # every link of the chain, as placement's silhouettes and look cost read them
    with torch.no_grad():
        frames = robot.chain.forward_kinematics(torch.from_numpy(q), end_only=False)
    assert set(chain.link_names) == set(frames)
    poses = chain.link_poses(q, chain.link_names)
    for name in chain.link_names:
        np.testing.assert_allclose(poses[name], frames[name].get_matrix().numpy(), atol=1e-12, err_msg=name)


def test_numpy_chain_is_faster_per_call(robots):
    robot = robots("ur10_2f85")
    chain = NumpyChain(robot)
    q = robot.sample_joints(1, np.random.default_rng(4))

    def per_call(f, n=100):
        f()
        t = time.perf_counter()
        for _ in range(n):
            f()
        return (time.perf_counter() - t) / n

    def pk():
        with torch.no_grad():
            qt = torch.from_numpy(q)
            robot.chain.jacobian(qt)
            robot.chain.forward_kinematics(qt)

    # measured 0.27 against 1.0-1.1 ms here; a loose factor for a loaded machine
    assert per_call(lambda: chain.fk_jacobian(q)) < 0.6 * per_call(pk)


def test_pose_error_is_exact_near_zero():
    """atan2 keeps a 1e-7 rad orientation error exact where arccos of the cosine loses it."""
    from embodiswap.robots.geometry import rot_axis

    T = np.eye(4)
    T2 = np.eye(4)
    T2[:3, :3] = rot_axis([0.3, -0.5, 0.8], 1e-7)
    assert pose_error(T, T2)[1] == pytest.approx(1e-7, rel=1e-6)
    T2[:3, :3] = rot_axis([0.0, 1.0, 0.0], np.pi - 1e-3)
    assert pose_error(T, T2)[1] == pytest.approx(np.pi - 1e-3, rel=1e-9)
