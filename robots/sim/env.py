"""A simulated episode: one task's scene, the robot placed as the compositing places it, the head camera.

The loop the paper deploys (PAPER.md section 8), in PyBullet:

    env = SimEpisode.create("open", seed=3, robot=load_robot("ur10_2f85"))
    obs = env.observe()                      # the rendered frame, proprioception, location
    while not env.done:
        T_rel = policy.act(obs)              # (4, 4) relative hand pose, current hand frame
        env.step(env.T_world_hand @ T_rel)   # IK -> joint targets -> controller -> physics
        obs = env.observe()

What makes the robot meet what its training composites showed it:
- the scene is built by the same scripted action (props, sizes, randomisation) as the synthetic
  human demonstrations, and the head camera moves by the same rule (`scene.HeadMotion`, following
  the hand), with the same egocentric intrinsics;
- the robot's base is placed by `robots.placement.place_base`, the rule the compositing uses, on
  the demonstration's hand trajectory in this scene; the arm starts from the configuration that
  rule chooses;
- the frame is drawn like a composite: the scene rendered with its light, the robot rendered alone
  by `RobotRenderer` (the compositing's renderer), joined by nearer depth (`robots.composite`).

The arm is position-controlled kinematically (a UR's own joint servo tracks far better than a
learned policy needs): each control period the joints move linearly from where they are to the IK
solution of the target, at most `max_joint_speed` rad/s, in physics steps of `tasks.SIM_DT`. The
grasp and the props are simulated (see `tasks`): in compliant mode (open, close) the arm yields to
the mechanism after each move; in position mode (pour, cut, place) the move stops on contact.
"""

from __future__ import annotations

import zlib
from dataclasses import dataclass, field

import numpy as np

from embodiswap.robots._pybullet import pybullet, quiet_fds
from embodiswap.robots.camera import LENS_BLUR_PX, PinholeCamera, lens_blur, render
from embodiswap.robots.composite import composite
from embodiswap.robots.geometry import invert_pose, make_T, rot_axis
from embodiswap.robots.hand import keypoints_world, sample_hand_shape
from embodiswap.robots.ik import pose_error, refine, solve_poses
from embodiswap.robots.render import RobotRenderer
from embodiswap.robots.retarget import aperture, hand_frame
from embodiswap.robots.robot import Robot
from embodiswap.robots.sim.actions import ACTIONS
from embodiswap.robots.sim.scene import Builder, HeadMotion, build_room, egocentric_camera, sample_lighting
from embodiswap.robots.sim.tasks import SIM_DT, SIM_TASKS, Criterion, SimTask


@dataclass(frozen=True)
class EpisodeSettings:
    """How an episode is set up (all of it seeded per trial).

    Attributes:
        size: (W, H) of the rendered frames, pixels (the composites' size).
        fps: frame rate of the human demonstrations, frames per second.
        demo_frames: frames of a demonstration (its duration is demo_frames / fps).
        control_dt_s: one policy step, seconds of motion (the label's look-ahead for the action).
        grasp_offset_m: grasp offsets are uniform within this, per axis, metres.
        grasp_offset_deg: and a rotation about a random axis up to this, degrees.
        max_joint_speed: joint speed limit, rad/s.
        location_noise_m: std of the noise on the action location (the paper's noisy pour estimate).
    """

    size: tuple[int, int] = (320, 240)
    fps: float = 30.0
    demo_frames: int = 36
    control_dt_s: float = 0.2
    grasp_offset_m: float = 0.008
    grasp_offset_deg: float = 5.0
    max_joint_speed: float = 2.0
    location_noise_m: float = 0.0

    @property
    def demo_duration_s(self) -> float:
        """Length of a demonstration, seconds."""
        return (self.demo_frames - 1) / self.fps


@dataclass
class Observation:
    """What a policy sees at one step.

    Attributes:
        rgb: (H, W, 3) uint8 the frame with the robot in it.
        K: (3, 3) intrinsics, pixels.
        T_camera_hand: (4, 4) the robot's hand frame in the camera frame (the labels' proprioception).
        location_camera: (3,) the action location in the camera frame, metres (zeros: none).
        start_camera: (3,) where the episode's hand started, in the camera frame, metres (the
            `labels/start` of training data: the "progress" inputs read it).
        step: policy steps taken so far.
        t_s: simulated time, seconds.
    """

    rgb: np.ndarray
    K: np.ndarray
    T_camera_hand: np.ndarray
    location_camera: np.ndarray
    step: int
    t_s: float
    start_camera: np.ndarray = field(default_factory=lambda: np.zeros(3))


@dataclass
class StepRecord:
    """One policy step: what was asked, what was reached, and the criterion after it."""

    step: int
    T_world_hand_target: np.ndarray
    T_world_hand_reached: np.ndarray
    ik_error: tuple[float, float]
    contact: bool
    criterion: Criterion
    note: str = ""


@dataclass
class SimEpisode:
    """One trial of one task. Build with `SimEpisode.create`; `close()` when done."""

    task: SimTask
    robot: Robot
    settings: EpisodeSettings
    seed: int
    camera: PinholeCamera
    head: HeadMotion
    lighting: dict
    T_world_base: np.ndarray
    q: np.ndarray
    aperture_m: float
    renderer: RobotRenderer
    location_world: np.ndarray | None
    location_noise: np.ndarray
    placement_report: dict = field(default_factory=dict)
    start_world: np.ndarray = field(default_factory=lambda: np.zeros(3))
    """Where the hand was when the episode began (after the held pieces settled), world frame."""
    t_s: float = 0.0
    steps: int = 0
    phase: float = 0.0
    history: list[StepRecord] = field(default_factory=list)
    failure: str = ""

    @classmethod
    def create(cls, task: str, seed: int, robot: Robot, settings: EpisodeSettings | None = None) -> "SimEpisode":
        """Build the scene, place the robot, grasp. Raises KeyError for an unknown task."""
        from embodiswap.robots.placement import place_base

        if task not in SIM_TASKS:
            raise KeyError(f"unknown simulated task {task!r}; known: {', '.join(SIM_TASKS)}")
        settings = settings or EpisodeSettings()
        pb = pybullet()
        rng = np.random.default_rng([seed, zlib.crc32(f"sim-{task}".encode())])
        shape = sample_hand_shape(rng, "right")
        light = sample_lighting(rng)
        with quiet_fds():
            client = pb.connect(pb.DIRECT)
        pb.setGravity(0, 0, -9.81, physicsClientId=client)
        pb.setTimeStep(SIM_DT, physicsClientId=client)
        b = Builder(client, 1.0)
        act = ACTIONS[task](rng, shape)
        act.build(b)
        build_room(b, rng)
        head = HeadMotion(rng, act.focus())
        sim_task = SIM_TASKS[task](act, b, rng)
        W, H = settings.size
        camera = egocentric_camera(W, H)
        # The compositing's base placement, on this scene's demonstration (hand and head as a
        # person would have moved them).
        # The hand frame everything uses is the paper's G, made from the demonstration hand's 21
        # keypoints exactly as the pipeline's retarget step makes it (not the procedural hand's own
        # link frame): the composites put the robot's tool there, and the labels and the
        # proprioception are poses of G.
        n = settings.demo_frames
        us = [t / (n - 1) for t in range(n)]
        T_synth = np.stack([sim_task.demo_hand(u) for u in us])
        kp = np.stack([keypoints_world(shape, act.state(u).angles, T) for u, T in zip(us, T_synth)])
        T_hand, ok = hand_frame(kp, "right")
        if not ok.all():
            raise RuntimeError(f"{task} seed {seed}: the demonstration hand's keypoints give no hand frame")
        T_cam = np.stack([head.pose(t / settings.fps, T_hand[t, :3, 3]) for t in range(n)])
        placement = place_base(robot, robot.tool_from_hand(T_hand), None, T_cam, hand="right")
        # a randomised grasp: the hand starts off the demonstration's grasp by a small offset
        axis = rng.normal(size=3)
        noise = make_T(rot_axis(axis, np.deg2rad(rng.uniform(-1, 1) * settings.grasp_offset_deg)),
                       rng.uniform(-1, 1, 3) * settings.grasp_offset_m)
        T_hand0 = T_hand[0] @ noise
        T_base_tool0 = invert_pose(placement.T_world_base) @ robot.tool_from_hand(T_hand0)
        seed_q = None if placement.q_start is None else placement.q_start[None]
        qs, err = solve_poses(robot, T_base_tool0[None], seeds=seed_q)
        q0 = qs[0]
        ap = float(aperture(kp[:1], robot.gripper.aperture_range_m)[0])
        location = act.target_point if task in ("place", "pour") and act.target_point is not None else None
        env = cls(task=sim_task, robot=robot, settings=settings, seed=seed, camera=camera, head=head,
                  lighting=light.render_kwargs(), T_world_base=placement.T_world_base, q=q0, aperture_m=ap,
                  renderer=RobotRenderer(robot, camera), location_world=None if location is None else np.asarray(location, float),
                  location_noise=rng.normal(0.0, 1.0, 3) * settings.location_noise_m,
                  placement_report=dict(placement.report, start_ik_error_mm=float(err[0, 0] * 1000)))
        sim_task.attach(env.T_world_hand)
        # let the held pieces settle before the first frame
        env._simulate(int(0.3 / SIM_DT), env.T_world_hand, stop_on_contact=False)
        env.start_world = env.T_world_hand[:3, 3].copy()
        return env

    # -- state -------------------------------------------------------------------------------

    @property
    def client(self) -> int:
        return self.task.client

    @property
    def T_world_hand(self) -> np.ndarray:
        """(4, 4) the robot's hand frame (the paper's gripper frame G) in the world."""
        return self.T_world_base @ self.robot.fk(self.q)[0] @ self.robot.T_tool_hand

    def T_world_camera(self) -> np.ndarray:
        """(4, 4) the head camera now: it follows the hand as the person's head did."""
        return self.head.pose(self.t_s, self.T_world_hand[:3, 3])

    def criterion(self) -> Criterion:
        """The task's success criterion now."""
        return self.task.criterion()

    @property
    def success(self) -> bool:
        return self.criterion().success

    @property
    def done(self) -> bool:
        """Success, or the episode cannot go on (grasp lost, object released)."""
        return self.success or self.task.finished() or bool(self.failure)

    # -- observation -----------------------------------------------------------------------

    def render(self) -> tuple[np.ndarray, np.ndarray]:
        """The frame as a composite: (H, W, 3) uint8 and the camera pose (4, 4) it was taken from."""
        T_wc = self.T_world_camera()
        self.task.sync_visuals()
        scene_rgb, scene_depth, _ = render(self.client, self.camera, T_wc, **self.lighting)
        # the scene through the synthetic source's camera (its lens blur), the robot drawn sharp
        # over it, as the pipeline composites it onto the demonstrations it was trained on
        scene_rgb = lens_blur(scene_rgb, LENS_BLUR_PX)
        rgb, depth, mask = self.renderer.render(self.q, self.aperture_m, self.T_world_base, T_wc)
        return composite(scene_rgb, scene_depth, rgb, depth, mask), T_wc

    def observe(self) -> Observation:
        """Render the frame and gather the proprioception and location the policy is trained with."""
        rgb, T_wc = self.render()
        T_cw = invert_pose(T_wc)
        loc = np.zeros(3)
        if self.location_world is not None:
            loc = (T_cw @ np.append(self.location_world, 1.0))[:3] + self.location_noise
        return Observation(rgb=rgb, K=self.camera.K.copy(), T_camera_hand=T_cw @ self.T_world_hand,
                           location_camera=loc, step=self.steps, t_s=self.t_s,
                           start_camera=(T_cw @ np.append(self.start_world, 1.0))[:3])

    # -- acting ----------------------------------------------------------------------------

    def solve(self, T_world_hand: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Joints (J,) reaching a hand pose, seeded from the current ones, and the error [m, rad]."""
        ik = self.robot.spec.ik
        T_base_tool = invert_pose(self.T_world_base) @ self.robot.tool_from_hand(T_world_hand)
        q = refine(self.robot, self.q[None], T_base_tool[None], max(ik.refine_iterations, 30), ik)[0]
        err = pose_error(self.robot.fk(q)[0], T_base_tool)
        if err[0] > ik.max_position_error_m or err[1] > ik.max_orientation_error_rad:
            qs, es = solve_poses(self.robot, T_base_tool[None], seeds=self.q[None])
            if es[0, 0] + es[0, 1] * 0.1 < err[0] + err[1] * 0.1:
                q, err = qs[0], es[0]
        return q, err

    def _simulate(self, n: int, T_world_hand: np.ndarray, stop_on_contact: bool) -> bool:
        pb = pybullet()
        for _ in range(n):
            self.task.hold(T_world_hand)
            pb.stepSimulation(physicsClientId=self.client)
            if stop_on_contact and self.task.in_contact():
                self.task.on_contact()
                return True
        return False

    def step(self, T_world_hand_target: np.ndarray) -> StepRecord:
        """One control period: IK to the target, move the joints there, simulate, comply.

        The move takes `control_dt_s` (longer if the joint speed limit needs it); in position mode
        with a contact stop it ends at the first contact.
        """
        s = self.settings
        q_target, err = self.solve(T_world_hand_target)
        q0 = self.q.copy()
        dq = q_target - q0
        n = max(int(round(s.control_dt_s / SIM_DT)), int(np.ceil(np.max(np.abs(dq)) / (s.max_joint_speed * SIM_DT))))
        # only a new contact stops a move (one present at its start is where the last move stopped)
        stop = self.task.stop_on_contact and not self.task.in_contact()
        contact = False
        sub = 4  # physics steps per joint update (the FK of the arm is the costly part)
        k = 0
        while k < n:
            k = min(n, k + sub)
            self.q = q0 + dq * (k / n)
            contact = self._simulate(sub, self.T_world_hand, stop)
            self.t_s += sub * SIM_DT
            if contact:
                break
        note = ""
        if self.task.mode == "compliant":
            self._simulate(int(self.task.catch_up_s / SIM_DT), self.T_world_hand, stop_on_contact=False)
            self.t_s += self.task.catch_up_s
            yielded = self.task.yielded_hand(self.T_world_hand)
            if self.task.finished():
                self.failure = getattr(self.task, "lost", "") or "the grasp was lost"
            elif not np.allclose(yielded, self.T_world_hand, atol=1e-6):
                self.q, _ = self.solve(yielded)
        if self.task.finished() and not self.failure and not self.success:
            self.failure = "set down away from the target: " + self.criterion().detail
        if err[0] > self.robot.spec.ik.max_position_error_m * 10:
            note = f"target unreachable: IK error {err[0] * 1000:.0f} mm"
        self.steps += 1
        rec = StepRecord(self.steps, np.asarray(T_world_hand_target), self.T_world_hand, (float(err[0]), float(np.rad2deg(err[1]))),
                         contact, self.criterion(), note)
        self.history.append(rec)
        return rec

    def settle(self, seconds: float = 1.0) -> None:
        """Hold still and let the props come to rest (pieces in flight land)."""
        self._simulate(int(seconds / SIM_DT), self.T_world_hand, stop_on_contact=False)
        self.t_s += seconds

    def close(self) -> None:
        """Free the PyBullet clients."""
        pb = pybullet()
        self.renderer.close()
        if pb.isConnected(self.client):
            pb.disconnect(self.client)
