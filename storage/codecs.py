"""Codecs for the arrays of a dataset, named by short spec strings.

A codec spec is ``NAME`` or ``NAME:LEVEL``: ``"zstd"`` / ``"zstd:5"`` (lossless, any array;
multi-byte dtypes are byte-shuffled by Blosc before zstd),
``"jpeg:90"`` and ``"avif:80"`` (lossy, quality 1-100), ``"jpegxl:90"`` (lossy) or
``"jpegxl:lossless"``, ``"png"`` (lossless). The image codecs take uint8 frames, ``(T, H, W)`` or
``(T, H, W, C)`` with C in 1, 3, 4, and encode each frame of a chunk on its own, so a chunk of k
frames is k image files in one blob (see `ImageFramesCodec`).

Zarr 3 has no image codec of its own and imagecodecs wraps its codecs only for Zarr 2, so
`ImageFramesCodec` is a Zarr v3 array-to-bytes codec, registered with zarr under
`IMAGE_CODEC_NAME` when this module is imported (``embodiswap.storage`` imports it). Readers of
a dataset therefore need ``embodiswap`` installed and imported to decode image arrays.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Callable

import imagecodecs
import numpy as np
import zarr.registry
from zarr.abc.codec import ArrayBytesCodec
from zarr.codecs import BloscCodec, BytesCodec, Crc32cCodec, ZstdCodec
from zarr.core.common import parse_named_configuration

if TYPE_CHECKING:
    from typing import Self

    from zarr.core.array_spec import ArraySpec
    from zarr.core.buffer import Buffer, NDBuffer

IMAGE_CODEC_NAME = "embodiswap.image_frames"
"""The codec's name in each array's ``zarr.json``."""

_MAGIC = b"ESF1"  # chunk blob: magic, uint32 frame count, uint32 byte length per frame, frames
LOSSLESS = "lossless"


@dataclass(frozen=True)
class _Format:
    """One image format: how to encode a frame at a level, and how to decode it."""

    encode: Callable[[np.ndarray, int | None], bytes]
    decode: Callable[[bytes], np.ndarray]
    default_level: int | str | None
    channels: tuple[int, ...]
    lossy: bool
    description: str


def _jpegxl_encode(frame: np.ndarray, level: int | None) -> bytes:
    if level is None:
        # effort 1: lossless JPEG XL at effort 1 was 6x faster to encode than PNG and 2x smaller
        return imagecodecs.jpegxl_encode(frame, lossless=True, effort=1, numthreads=1)
    return imagecodecs.jpegxl_encode(frame, level=level, effort=3, numthreads=1)


# Settings were chosen from tests/benchmarks/bench_storage.py; see README "Storage codecs".
_FORMATS: dict[str, _Format] = {
    "jpeg": _Format(
        encode=lambda f, q: imagecodecs.jpeg8_encode(f, level=q),
        decode=imagecodecs.jpeg8_decode,
        default_level=90,
        channels=(1, 3),
        lossy=True,
        description="baseline JPEG (libjpeg-turbo), quality 1-100",
    ),
    "avif": _Format(
        # speed 8: speed 6 was 3x slower to encode for 5% fewer bytes on real frames
        encode=lambda f, q: imagecodecs.avif_encode(f, level=q, speed=8, numthreads=1),
        decode=lambda b: imagecodecs.avif_decode(b, numthreads=1),
        default_level=80,
        channels=(1, 3, 4),
        lossy=True,
        description="AVIF (libavif, speed 8), quality 1-100",
    ),
    "jpegxl": _Format(
        encode=_jpegxl_encode,
        decode=lambda b: imagecodecs.jpegxl_decode(b, numthreads=1),
        default_level=90,
        channels=(1, 3, 4),
        lossy=True,
        description="JPEG XL, quality 1-100 (effort 3), or 'lossless' (effort 1)",
    ),
    "png": _Format(
        # the fast settings OpenCV uses (imagecodecs.png_encode documents them)
        encode=lambda f, _: imagecodecs.png_encode(f, level=1, strategy=3, filter=16),
        decode=imagecodecs.png_decode,
        default_level=None,
        channels=(1, 3, 4),
        lossy=False,
        description="PNG, fast settings, lossless",
    ),
}

ZSTD_DEFAULT_LEVEL = 3
"""zstd level 3: masks and depth compress hundreds of times at it (REFERENCE.md); higher levels
cost write time for little."""


@dataclass(frozen=True)
class CodecSpec:
    """A parsed codec spec string.

    Attributes:
        name: ``"zstd"`` or an image format (``"jpeg"``, ``"avif"``, ``"jpegxl"``, ``"png"``).
        level: zstd level, image quality 1-100, or None (lossless image / no level).
    """

    name: str
    level: int | None

    @property
    def is_image(self) -> bool:
        """True for the per-frame image codecs (they need uint8 frames)."""
        return self.name in _FORMATS

    @property
    def lossy(self) -> bool:
        """True when decoding does not give back the written bytes."""
        return self.is_image and _FORMATS[self.name].lossy and self.level is not None

    def __str__(self) -> str:
        if self.name == "zstd":
            return f"zstd:{self.level}"
        if self.level is None:
            return self.name if not _FORMATS[self.name].lossy else f"{self.name}:{LOSSLESS}"
        return f"{self.name}:{self.level}"

    def zarr_codecs(self, dtype: np.dtype | str = "uint8", *, checksum: bool = True) -> dict[str, Any]:
        """Keyword arguments for `zarr.create_array`: ``serializer`` and ``compressors``.

        Args:
            dtype: the array's dtype. zstd of a multi-byte dtype runs through Blosc with a byte
                shuffle first (same zstd level): lossless, and float32 depth came out 2.3x smaller
                than raw instead of 1.3x with plain zstd.
            checksum: end the chain with Zarr v3's standard ``crc32c`` codec (4 bytes a chunk), so
                a flipped or truncated chunk fails its checksum on read instead of decoding to
                wrong values (plain zarr reads it; arrays written before it keep their chain).
        """
        crc = [Crc32cCodec()] if checksum else []
        if self.name == "zstd":
            itemsize = np.dtype(dtype).itemsize
            if itemsize > 1:
                blosc = BloscCodec(cname="zstd", clevel=self.level, shuffle="shuffle", typesize=itemsize)
                return {"serializer": BytesCodec(), "compressors": [blosc, *crc]}
            return {"serializer": BytesCodec(), "compressors": [ZstdCodec(level=self.level), *crc]}
        return {"serializer": ImageFramesCodec(format=self.name, level=self.level), "compressors": crc or None}

    def check_array(self, shape: tuple[int, ...], dtype: np.dtype) -> str | None:
        """Why an array of this shape and dtype cannot use this codec, or None if it can."""
        if not self.is_image:
            return None
        channels = _FORMATS[self.name].channels
        if np.dtype(dtype) != np.uint8:
            return f"codec {self} stores uint8 frames, got dtype {np.dtype(dtype)}"
        if len(shape) == 3 and 1 in channels:
            return None
        if len(shape) == 4 and shape[3] in channels:
            return None
        return f"codec {self} stores frames (T, H, W) or (T, H, W, C) with C in {channels}, got shape {tuple(shape)}"


def codec_names() -> list[str]:
    """The known codec names (spec strings without a level)."""
    return ["zstd", *_FORMATS]


def describe_codecs() -> dict[str, str]:
    """Codec name -> one line on what it is and which levels it takes."""
    return {
        "zstd": "zstd, lossless, level 1-9 (default 3); multi-byte dtypes byte-shuffled first (Blosc)",
        **{k: v.description for k, v in _FORMATS.items()},
    }


def parse_codec(spec: str) -> CodecSpec:
    """Parse a codec spec such as ``"jpeg:90"``, ``"zstd"`` or ``"jpegxl:lossless"``.

    Args:
        spec: ``NAME`` or ``NAME:LEVEL``; a missing level takes the codec's default.

    Returns:
        The parsed spec; ``str()`` of it is the canonical form (``"jpeg"`` -> ``"jpeg:90"``).

    Raises:
        ValueError: unknown name or a level out of range; the message lists the known codecs.
    """
    name, _, level_text = str(spec).strip().lower().partition(":")
    known = ", ".join(f"{k} ({v})" for k, v in describe_codecs().items())
    if name == "zstd":
        level = ZSTD_DEFAULT_LEVEL if not level_text else _parse_int(spec, level_text, 1, 9, known)
        return CodecSpec("zstd", level)
    if name not in _FORMATS:
        raise ValueError(f"unknown codec {spec!r}; known codecs: {known}")
    fmt = _FORMATS[name]
    if not fmt.lossy:
        if level_text not in ("", LOSSLESS):
            raise ValueError(f"codec {name!r} is lossless and takes no level, got {spec!r}")
        return CodecSpec(name, None)
    if level_text == LOSSLESS:
        if name != "jpegxl":
            raise ValueError(f"codec {name!r} has no lossless mode (jpegxl:lossless, png and zstd do)")
        return CodecSpec(name, None)
    level = fmt.default_level if not level_text else _parse_int(spec, level_text, 1, 100, known)
    return CodecSpec(name, int(level))


def _parse_int(spec: str, text: str, low: int, high: int, known: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise ValueError(f"codec {spec!r}: level {text!r} is not an integer; known codecs: {known}") from None
    if not low <= value <= high:
        raise ValueError(f"codec {spec!r}: level {value} is outside {low}-{high}")
    return value


@dataclass(frozen=True)
class ImageFramesCodec(ArrayBytesCodec):
    """Zarr v3 array-to-bytes codec: each frame of a ``(k, H, W[, C])`` uint8 chunk as one image.

    The chunk blob is ``b"ESF1"``, the frame count k (uint32 little-endian), k byte lengths
    (uint32), then the k encoded images. Frames are independent, so any image tool can read one
    out of a chunk. Use it through `CodecSpec.zarr_codecs` as the array's serializer, with no
    further compressor (the images are compressed already).

    Attributes:
        format: image format name, a key of the format table (``"jpeg"``, ``"avif"``, ...).
        level: quality 1-100, or None for the format's lossless mode.
    """

    is_fixed_size = False

    format: str
    level: int | None

    def __init__(self, *, format: str = "jpeg", level: int | None = 90) -> None:
        if format not in _FORMATS:
            raise ValueError(f"unknown image format {format!r}; known: {', '.join(_FORMATS)}")
        object.__setattr__(self, "format", format)
        object.__setattr__(self, "level", None if level is None else int(level))

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> Self:
        _, configuration = parse_named_configuration(data, IMAGE_CODEC_NAME)
        return cls(**configuration)  # type: ignore[arg-type]

    def to_dict(self) -> dict[str, Any]:
        return {"name": IMAGE_CODEC_NAME, "configuration": {"format": self.format, "level": self.level}}

    def validate(self, *, shape: tuple[int, ...], dtype: Any, chunk_grid: Any) -> None:
        problem = CodecSpec(self.format, self.level).check_array(tuple(shape), dtype.to_native_dtype())
        if problem:
            raise ValueError(problem)

    def _encode_sync(self, chunk_array: NDBuffer, chunk_spec: ArraySpec) -> Buffer | None:
        frames = np.ascontiguousarray(chunk_array.as_numpy_array())
        if frames.ndim == 4 and frames.shape[3] == 1:
            frames = frames[..., 0]
        encode = _FORMATS[self.format].encode
        blobs = [bytes(encode(frame, self.level)) for frame in frames]
        header = _MAGIC + struct.pack(f"<I{len(blobs)}I", len(blobs), *map(len, blobs))
        return chunk_spec.prototype.buffer.from_bytes(header + b"".join(blobs))

    def _decode_sync(self, chunk_bytes: Buffer, chunk_spec: ArraySpec) -> NDBuffer:
        raw = chunk_bytes.to_bytes()
        if raw[:4] != _MAGIC:
            raise ValueError(f"{IMAGE_CODEC_NAME}: chunk does not start with {_MAGIC!r}; the store is damaged")
        (count,) = struct.unpack_from("<I", raw, 4)
        lengths = struct.unpack_from(f"<{count}I", raw, 8)
        shape = tuple(chunk_spec.shape)
        if count != shape[0]:
            raise ValueError(f"{IMAGE_CODEC_NAME}: chunk holds {count} frames, its spec says {shape[0]}")
        out = np.empty(shape, dtype=np.uint8)
        decode = _FORMATS[self.format].decode
        offset = 8 + 4 * count
        for i, length in enumerate(lengths):
            out[i] = decode(raw[offset : offset + length]).reshape(shape[1:])
            offset += length
        return chunk_spec.prototype.nd_buffer.from_numpy_array(out)

    async def _encode_single(self, chunk_array: NDBuffer, chunk_spec: ArraySpec) -> Buffer | None:
        return self._encode_sync(chunk_array, chunk_spec)

    async def _decode_single(self, chunk_bytes: Buffer, chunk_spec: ArraySpec) -> NDBuffer:
        return self._decode_sync(chunk_bytes, chunk_spec)

    def compute_encoded_size(self, input_byte_length: int, chunk_spec: ArraySpec) -> int:
        raise NotImplementedError(f"{IMAGE_CODEC_NAME} output size depends on the image content")


zarr.registry.register_codec(IMAGE_CODEC_NAME, ImageFramesCodec)
