"""OmniEraser: remove the actor and its effects (shadows, reflections), the paper's inpainter.

OmniEraser is a LoRA for FLUX.1-dev used through the `FluxControlRemovalPipeline` of its own
repository (a diffusers pipeline file, not part of diffusers): the FLUX transformer's input
projection is widened to four times its channels (image, control image, mask ...) with the
new weights zero, the pipeline is built from a local FLUX.1-dev folder, and the LoRA is
loaded on it. Each frame is processed at `resolution_px` square and resized back. The output
is taken inside the body mask grown by `effects_margin_px` (where the actor's shadow lies),
and the input elsewhere; `effects_margin_px=None` keeps the whole generated frame.
"""

from __future__ import annotations

import importlib.util

import cv2
import numpy as np

from embodiswap.models.inpainting.lama import paste_inside
from embodiswap.models.masks import grow_mask
from embodiswap.models.optional import present, require
from embodiswap.models.protocols import ClipFrames
from embodiswap.models.weights import offline_hub, require_weights

WHAT = "the OmniEraser inpainting backend"
BASE_SOURCE = "the FLUX.1-dev release (huggingface.co/black-forest-labs/FLUX.1-dev, the whole diffusers folder; gated: accept its licence first)"
LORA_SOURCE = "the OmniEraser release (huggingface.co/theSure/Omnieraser: pytorch_lora_weights.safetensors)"
PIPELINE_SOURCE = "the OmniEraser repository (github.com/PRIS-CV/Omnieraser: pipeline_flux_control_removal.py)"


class OmniEraserInpaint:
    """Inpaint the actor and its effects with OmniEraser (FLUX.1-dev + LoRA), frame by frame.

    Args:
        base_dir: the local FLUX.1-dev diffusers folder.
        lora: the local OmniEraser LoRA file (pytorch_lora_weights.safetensors).
        pipeline_file: the local pipeline_flux_control_removal.py of the OmniEraser repository.
        device: torch device ("cuda"; FLUX needs about 32 GB, or `cpu_offload`).
        resolution_px: the square size frames are generated at (1024 as trained).
        steps: denoising steps.
        guidance_scale: FLUX guidance.
        prompt: the text prompt OmniEraser was trained with.
        seed: generator seed per frame, for reproducible results.
        effects_margin_px: take the output within this many pixels of the mask (shadows);
            None takes the whole generated frame.
        cpu_offload: diffusers' model CPU offload (less GPU memory, slower).
    """

    def __init__(
        self,
        base_dir: str | None = None,
        lora: str | None = None,
        pipeline_file: str | None = None,
        device: str = "cuda",
        resolution_px: int = 1024,
        steps: int = 28,
        guidance_scale: float = 3.5,
        prompt: str = "There is nothing here.",
        seed: int = 0,
        effects_margin_px: int | None = 32,
        cpu_offload: bool = False,
    ) -> None:
        base, lora_path, pipe_path = self.check_ready(base_dir=base_dir, lora=lora, pipeline_file=pipeline_file)
        self.torch = require("torch", what=WHAT)
        for module in ("diffusers", "transformers", "peft"):
            require(module, what=WHAT)
        offline_hub()
        torch = self.torch
        from diffusers import FluxTransformer2DModel

        spec = importlib.util.spec_from_file_location("omnieraser_pipeline", str(pipe_path))
        module = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(module)
        transformer = FluxTransformer2DModel.from_pretrained(str(base), subfolder="transformer", torch_dtype=torch.bfloat16, local_files_only=True)
        with torch.no_grad():  # OmniEraser's widened input projection; the LoRA fills the new columns
            old = transformer.x_embedder
            wide = torch.nn.Linear(old.in_features * 4, old.out_features, bias=old.bias is not None, dtype=transformer.dtype)
            wide.weight.zero_()
            wide.weight[:, : old.in_features].copy_(old.weight)
            if old.bias is not None:
                wide.bias.copy_(old.bias)
            transformer.x_embedder = wide
            transformer.register_to_config(in_channels=old.in_features * 4)
        pipe = module.FluxControlRemovalPipeline.from_pretrained(str(base), transformer=transformer, torch_dtype=torch.bfloat16, local_files_only=True)
        pipe.load_lora_weights(str(lora_path.parent), weight_name=lora_path.name)
        if cpu_offload:
            pipe.enable_model_cpu_offload()
        else:
            pipe = pipe.to(device)
        pipe.set_progress_bar_config(disable=True)
        self.pipe, self.device = pipe, device
        self.resolution_px, self.steps, self.guidance_scale = int(resolution_px), int(steps), float(guidance_scale)
        self.prompt, self.seed, self.effects_margin_px = prompt, int(seed), effects_margin_px

    @classmethod
    def check_ready(cls, *, base_dir: str | None, lora: str | None, pipeline_file: str | None):
        """What the constructor checks before it loads anything, without loading: the torch,
        diffusers, transformers and peft packages (found, not imported), then the FLUX.1-dev folder,
        the LoRA file and the pipeline file. Returns their paths.
        `embodiswap run` calls it before anything is written (`models.registry.backend_problem`)."""
        for module in ("torch", "diffusers", "transformers", "peft"):
            present(module, what=WHAT)
        return (require_weights(base_dir, what=WHAT, setting="base_dir", source=BASE_SOURCE, folder=True),
                require_weights(lora, what=WHAT, setting="lora", source=LORA_SOURCE),
                require_weights(pipeline_file, what=WHAT, setting="pipeline_file", source=PIPELINE_SOURCE))

    def inpaint_frame(self, frame: np.ndarray, mask: np.ndarray) -> np.ndarray:
        """(H, W, 3) uint8 generated frame with the actor removed, at the frame's size."""
        from PIL import Image

        H, W = mask.shape
        S = self.resolution_px
        image = Image.fromarray(cv2.resize(frame, (S, S), interpolation=cv2.INTER_AREA))
        control_mask = Image.fromarray(cv2.resize(mask.astype(np.uint8) * 255, (S, S), interpolation=cv2.INTER_NEAREST)).convert("RGB")
        generator = self.torch.Generator("cpu").manual_seed(self.seed)
        result = self.pipe(
            prompt=self.prompt, control_image=image, control_mask=control_mask, num_inference_steps=self.steps,
            guidance_scale=self.guidance_scale, height=S, width=S, generator=generator,
        ).images[0]  # fmt: skip
        return cv2.resize(np.asarray(result.convert("RGB")), (W, H), interpolation=cv2.INTER_CUBIC)

    def __call__(self, clip: ClipFrames, mask: np.ndarray) -> np.ndarray:
        rgb = np.asarray(clip.rgb, np.uint8)
        out = rgb.copy()
        for t in range(clip.num_frames):
            m = np.asarray(mask[t], bool)
            if not m.any():
                continue
            filled = self.inpaint_frame(rgb[t], m)
            out[t] = filled if self.effects_margin_px is None else paste_inside(rgb[t], filled, grow_mask(m, int(self.effects_margin_px)))
        return out
