"""Per-frame arrays <-> Arrow columns.

Scalars (shape (1,)) are plain columns and vectors are fixed-size lists, the types LeRobot's
Hugging Face features map to. Reading accepts variable-size lists too (older datasets) and
images embedded in parquet as {bytes, path} structs.
"""

from __future__ import annotations

import io
from collections.abc import Sequence

import numpy as np
import pyarrow as pa


def arrow_type(dtype: str, shape: Sequence[int]) -> pa.DataType:
    t = pa.from_numpy_dtype(np.dtype(dtype))
    if tuple(shape) == (1,):
        return t
    for n in reversed(tuple(shape)):
        t = pa.list_(t, int(n))
    return t


def to_arrow(values: np.ndarray, dtype: str, shape: Sequence[int]) -> pa.Array:
    """(T, *shape) values as a column of `arrow_type(dtype, shape)`."""
    arr = np.ascontiguousarray(values, dtype=np.dtype(dtype))
    if tuple(shape) == (1,):
        return pa.array(arr.reshape(len(arr)))
    col: pa.Array = pa.array(arr.reshape(-1))
    for n in reversed(tuple(shape)):
        col = pa.FixedSizeListArray.from_arrays(col, int(n))
    return col


def _is_list(t: pa.DataType) -> bool:
    return pa.types.is_list(t) or pa.types.is_large_list(t) or pa.types.is_fixed_size_list(t)


def from_arrow(
    column: pa.ChunkedArray | pa.Array, shape: Sequence[int] | None = None
) -> np.ndarray:
    """A column back to numpy: (T,) for scalars, (T, *shape) for list columns."""
    arr = column.combine_chunks() if isinstance(column, pa.ChunkedArray) else column
    rows = len(arr)
    t = arr.type
    if pa.types.is_string(t) or pa.types.is_large_string(t):
        return np.array(arr.to_pylist(), dtype=object)
    if pa.types.is_struct(t) and t.get_field_index("bytes") >= 0:
        return decode_images(arr)
    if not _is_list(t):
        return arr.to_numpy(zero_copy_only=False)
    flat = arr
    while _is_list(flat.type):
        flat = flat.flatten()
    values = flat.to_numpy(zero_copy_only=False)
    if rows == 0:
        return values.reshape(0, *(shape or ()))
    if shape is not None and int(np.prod(shape)) * rows == values.size:
        return values.reshape(rows, *shape)
    return values.reshape(rows, -1)


def decode_images(arr: pa.StructArray) -> np.ndarray:
    """Images embedded in parquet (LeRobot `image` features) as (T, H, W, 3) uint8."""
    try:
        from PIL import Image
    except ImportError as exc:  # Pillow is optional: only needed for image-in-parquet datasets
        raise ImportError(
            "this dataset stores images in parquet; reading them needs Pillow"
        ) from exc
    blobs = arr.field("bytes").to_pylist()
    if any(b is None for b in blobs):
        raise ValueError(
            "image column has rows without embedded bytes (external paths unsupported)"
        )
    return np.stack([np.asarray(Image.open(io.BytesIO(b)).convert("RGB")) for b in blobs])
