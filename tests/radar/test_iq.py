import numpy as np
import pytest

from unrio.errors import FormatError
from unrio.radar.iq import decode_coloradar, decode_iiqq, encode_coloradar, encode_iiqq


def test_iiqq_hand_built_bytes():
    # one chirp, one tx, one rx, 4 complex samples: groups of four int16 are Q0 Q1 I0 I1
    raw = np.array([10, 11, 1, 2, 12, 13, 3, 4], dtype="<i2").tobytes()
    iq = decode_iiqq(raw, (1, 1, 1, 4))
    assert iq.dtype == np.complex64
    assert iq[0, 0, 0].tolist() == [1 + 10j, 2 + 11j, 3 + 12j, 4 + 13j]


def test_iiqq_round_trip_and_axis_order():
    rng = np.random.default_rng(0)
    iq = (rng.integers(-2000, 2000, (64, 3, 4, 256)) + 1j * rng.integers(-2000, 2000, (64, 3, 4, 256)))
    raw = encode_iiqq(iq)
    assert raw.shape == (64, 3, 4, 512) and raw.dtype == np.dtype("<i2")
    assert raw.nbytes == 786_432
    np.testing.assert_array_equal(decode_iiqq(raw, (64, 3, 4, 256)), iq.astype(np.complex64))


def test_iiqq_wrong_size_names_expected_shape():
    with pytest.raises(FormatError, match=r"\[64, 3, 4, 512\]"):
        decode_iiqq(b"\x00" * 100, (64, 3, 4, 256))
    with pytest.raises(FormatError, match="int16"):
        decode_iiqq(np.zeros((64, 3, 4, 512), np.float32), (64, 3, 4, 256))


def test_coloradar_layout_hand_built():
    # (tx=2, rx=1, chirp=2, sample=1, IQ): values t,c encode position
    raw = np.array([1, -1, 2, -2, 3, -3, 4, -4], dtype="<i2")
    iq = decode_coloradar(raw.tobytes(), (2, 2, 1, 1))
    assert iq.shape == (2, 2, 1, 1)
    # tx0: chirp0=1-1j, chirp1=2-2j ; tx1: chirp0=3-3j, chirp1=4-4j
    assert iq[:, 0, 0, 0].tolist() == [1 - 1j, 2 - 2j]
    assert iq[:, 1, 0, 0].tolist() == [3 - 3j, 4 - 4j]
    np.testing.assert_array_equal(encode_coloradar(iq).reshape(-1), raw)


def test_quantisation_clips():
    raw = encode_iiqq(np.full((1, 1, 1, 2), 1e6 - 1e6j))
    assert raw.max() == 32767 and raw.min() == -32768
