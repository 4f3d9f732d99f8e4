"""No depth model: the robot is always drawn in front of the scene.

Without metric scene depth nothing can say which scene pixels are nearer than the robot, so
this backend returns +inf everywhere and `scene_occlusion=False`; the pipeline records that in
the clip's attributes ("no scene occlusion") so a reader knows the composite never hides the
robot behind a scene object (a table edge, a cupboard door).
"""

from __future__ import annotations

import numpy as np

from embodiswap.models.protocols import ClipFrames, DepthEstimate, HandTrack


class NoDepth:
    """+inf depth for every pixel, marked as no scene occlusion.

    The array is a read-only broadcast view (no memory per frame); copy it before writing.
    """

    def __call__(self, clip: ClipFrames, hands: HandTrack) -> DepthEstimate:
        W, H = clip.size
        depth = np.broadcast_to(np.float32(np.inf), (clip.num_frames, H, W))
        return DepthEstimate(depth_m=depth, scene_occlusion=False)
