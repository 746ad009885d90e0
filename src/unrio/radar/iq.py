"""Raw ADC decoding and encoding.

Two layouts, one output: complex64 IQ of shape ``(chirp, tx, rx, sample)``.

* DCA1000 / IQ1M ``radar/iq``: int16 ``[chirp, tx, rx, 2·sample]``, little-endian, "IIQQ" interleave —
  each group of four int16 is ``Q[2k], Q[2k+1], I[2k], I[2k+1]``.
* ColoRadar ``frame_<i>.bin``: int16 ``(tx, rx, chirp, sample, [I, Q])``, little-endian.

The encoders are the exact inverses (used by the simulator and by test fixtures); they round to int16 and
clip, counting nothing — quantisation is the caller's model.
"""

from __future__ import annotations

import numpy as np

from unrio.errors import FormatError

INT16 = np.dtype("<i2")


def _as_int16(raw: np.ndarray | bytes, expected_shape: tuple[int, ...], what: str) -> np.ndarray:
    n_expected = int(np.prod(expected_shape))
    if isinstance(raw, bytes | bytearray | memoryview):
        nbytes = len(raw)
        if nbytes != 2 * n_expected:
            raise FormatError(f"{what}: expected {2 * n_expected} bytes (int16 {list(expected_shape)}), "
                              f"found {nbytes} bytes")
        return np.frombuffer(raw, dtype=INT16).reshape(expected_shape)
    arr = np.asarray(raw)
    if arr.dtype.kind != "i" or arr.dtype.itemsize != 2:
        raise FormatError(f"{what}: expected dtype int16, found {arr.dtype}")
    if arr.size != n_expected:
        raise FormatError(f"{what}: expected int16 shape {list(expected_shape)} ({n_expected} values), "
                          f"found shape {list(arr.shape)} ({arr.size} values)")
    return arr.reshape(expected_shape)


def decode_iiqq(raw: np.ndarray | bytes, shape: tuple[int, int, int, int], what: str = "radar/iq") -> np.ndarray:
    """DCA1000 IIQQ int16 ``[chirp, tx, rx, 2·sample]`` → complex64 ``(chirp, tx, rx, sample)``.

    ``shape`` is the complex shape ``(chirp, tx, rx, sample)``; ``sample`` must be even.
    """
    n_c, n_t, n_r, n_s = shape
    if n_s % 2:
        raise FormatError(f"{what}: expected an even number of samples per chirp for IIQQ, found {n_s}")
    x = _as_int16(raw, (n_c, n_t, n_r, 2 * n_s), what).astype(np.float32)
    iq = np.empty(shape, dtype=np.complex64)
    iq.real[..., 0::2] = x[..., 2::4]
    iq.real[..., 1::2] = x[..., 3::4]
    iq.imag[..., 0::2] = x[..., 0::4]
    iq.imag[..., 1::2] = x[..., 1::4]
    return iq


def _quantise(x: np.ndarray) -> np.ndarray:
    return np.clip(np.rint(x), -32768, 32767).astype(INT16)


def encode_iiqq(iq: np.ndarray) -> np.ndarray:
    """complex ``(chirp, tx, rx, sample)`` → int16 ``[chirp, tx, rx, 2·sample]`` in IIQQ order (rounded, clipped)."""
    iq = np.asarray(iq)
    if iq.ndim != 4 or iq.shape[-1] % 2:
        raise FormatError(f"encode_iiqq: expected complex (chirp, tx, rx, even sample), found shape {iq.shape}")
    out = np.empty(iq.shape[:-1] + (2 * iq.shape[-1],), dtype=INT16)
    re, im = _quantise(iq.real), _quantise(iq.imag)
    out[..., 0::4] = im[..., 0::2]
    out[..., 1::4] = im[..., 1::2]
    out[..., 2::4] = re[..., 0::2]
    out[..., 3::4] = re[..., 1::2]
    return out


def decode_coloradar(raw: np.ndarray | bytes, shape: tuple[int, int, int, int],
                     what: str = "frame.bin") -> np.ndarray:
    """ColoRadar int16 ``(tx, rx, chirp, sample, [I, Q])`` → complex64 ``(chirp, tx, rx, sample)``.

    ``shape`` is the complex output shape ``(chirp, tx, rx, sample)``.
    """
    n_c, n_t, n_r, n_s = shape
    x = _as_int16(raw, (n_t, n_r, n_c, n_s, 2), what).astype(np.float32)
    iq = (x[..., 0] + 1j * x[..., 1]).astype(np.complex64)
    return np.ascontiguousarray(iq.transpose(2, 0, 1, 3))


def encode_coloradar(iq: np.ndarray) -> np.ndarray:
    """complex ``(chirp, tx, rx, sample)`` → int16 ``(tx, rx, chirp, sample, 2)`` (rounded, clipped)."""
    iq = np.asarray(iq)
    if iq.ndim != 4:
        raise FormatError(f"encode_coloradar: expected complex (chirp, tx, rx, sample), found shape {iq.shape}")
    t = iq.transpose(1, 2, 0, 3)
    return np.ascontiguousarray(np.stack([_quantise(t.real), _quantise(t.imag)], axis=-1))
