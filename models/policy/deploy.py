"""A trained policy in the closed loop: one observation in, the relative hand pose out.

The observation is prepared exactly as evaluation prepares a held-out frame (PAPER.md section 8:
"a square crop of the image is fed to the network"): the centred square crop resized to the
backbone's input size (`augment(train=False)`), the proprioception (the hand frame in the camera
frame, as `labels/proprio` stores it) and the action location (camera frame; with the "progress"
inputs, where the episode began, as `labels/start` stores it), each fed or replaced by its
placeholder per the action's input table, as in training.
"""

from __future__ import annotations

import numpy as np
import torch

from embodiswap.models.policy.augment import AugmentSettings, augment
from embodiswap.models.policy.policy import Policy
from embodiswap.models.policy.probe import InputMode
from embodiswap.robots.geometry import label_to_pose


class ModelPolicy:
    """Wraps a trained `Policy` for `embodiswap.robots.sim.policies.run_trial` (or a real robot).

    Args:
        policy: the trained policy (put in eval mode here).
        name: shown in reports (e.g. the model folder).
        device: where it runs.
        control_dt_s: the look-ahead of the labels it learned, seconds: one predicted relative pose
            spans this long, so the loop steps at this period (None: the caller's default).
    """

    def __init__(self, policy: Policy, name: str = "model", device: str | torch.device = "cpu",
                 control_dt_s: float | None = None) -> None:
        self.policy = policy.to(device).eval()
        self.name = name
        self.control_dt_s = control_dt_s
        self.device = torch.device(device)
        info = policy.backbone.info
        if info.input == "features":
            raise ValueError(f"backbone {info.name!r} runs on precomputed features; the closed loop needs a pixel backbone")
        self.settings = AugmentSettings(out_size=info.img_size or 224)
        self.clip_frames = int(info.clip_frames or 0)
        self.past: list[np.ndarray] = []

    def reset(self, episode=None) -> None:
        self.past = []

    def input_tensor(self, rgb: np.ndarray, K: np.ndarray) -> torch.Tensor:
        """(1, 3, S, S) or (1, 3, T, S, S): the evaluation crop of the frame (and its past frames)."""
        if self.clip_frames:
            self.past = (self.past + [rgb])[-self.clip_frames:]
            clip = [self.past[0]] * (self.clip_frames - len(self.past)) + self.past
            pixels = np.stack(clip)
        else:
            pixels = rgb
        out = augment(pixels, K, np.random.default_rng(0), self.settings, train=False)
        return out.frame.unsqueeze(0)

    @torch.no_grad()
    def predict(self, rgb: np.ndarray, K: np.ndarray, T_camera_hand: np.ndarray, location_camera: np.ndarray) -> np.ndarray:
        """The 9-number label (translation, metres; 6D rotation) for one frame."""
        x = self.input_tensor(np.asarray(rgb), np.asarray(K)).to(self.device)
        proprio = torch.as_tensor(np.asarray(T_camera_hand, np.float32)[None], device=self.device)
        location = torch.as_tensor(np.asarray(location_camera, np.float32)[None], device=self.device)
        return self.policy(x, proprio, location)[0].float().cpu().numpy()

    def act(self, obs) -> np.ndarray:
        """(4, 4) relative hand pose for the next control period (current hand frame)."""
        start = self.policy.inputs.location is InputMode.START  # the "progress" inputs: where the episode began
        label = self.predict(obs.rgb, obs.K, obs.T_camera_hand, obs.start_camera if start else obs.location_camera)
        return np.asarray(label_to_pose(label.astype(np.float64)))
