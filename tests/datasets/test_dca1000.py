"""DCA1000 captures, byte-exact: fixtures are written value by value from the layouts in the reader's
docstring (TI SWRA581 descriptions), not with the reader's own encoder.

* xwr14 (xWR12xx/14xx): per chirp, per ADC sample: I(lane 0..L−1) then Q(lane 0..L−1), RX r on lane r.
* xwr16 (xWR16xx/18xx/68xx): per chirp, per RX, per sample pair k: A(2k) A(2k+1) B(2k) B(2k+1), (A, B) = (I, Q)
  or (Q, I) (SDK adcbufCfg sampleSwap 1).
Chirps of a loop are stored in firing order; frames back to back; little-endian int16.
"""

import struct
from pathlib import Path

import numpy as np
import pytest

from unrio.datasets.dca1000 import Dca1000Trace, decode_frame, encode_frame, read_raw_log, zero_runs
from unrio.datasets.registry import guess_kind, open_trace
from unrio.errors import DatasetError

REAL = Path(__file__).resolve().parents[2] / ".." / "shared" / "realdata" / "Radar-Musical-Instrument"

SDK_CFG = """\
dfeDataOutputMode 1
channelCfg 15 7 0
adcCfg 2 1
adcbufCfg -1 0 {swap} 1 1
profileCfg 0 77 7 3 39 0 0 100 1 {n_s} 7200 0 0 30
chirpCfg 0 0 0 0 0 0 0 1
chirpCfg 1 1 0 0 0 0 0 4
chirpCfg 2 2 0 0 0 0 0 2
frameCfg 0 2 {loops} 0 50 1 0
"""


def studio_log(rx_mask=15, lanes_mask=15, loops=4, n_s=16):
    f_lsb, s_lsb = 3.6e9 / 2**26, 3.6e9 * 900 / 2**26 * 1e6
    lines = ["select_chip_version,AR1443,0,", f"ChannelConfig,5,{rx_mask},0,", "AdcOutConfig,2,1,0,",
             f"DataFmtConfig,{rx_mask},2,1,0,0,0,", f"LaneConfig,{lanes_mask},0,",
             f"ProfileConfig,0,{round(77e9 / f_lsb)},1000,600,4000,0,0,{round(60e12 / s_lsb)},0,{n_s},5000,0,0,30,0,",
             "ChirpConfig,0,0,0,0,0,0,0,1,0,", "ChirpConfig,1,1,0,0,0,0,0,4,0,",
             f"FrameConfig,0,1,0,{loops},{round(0.05 / 5e-9)},0,{2 * n_s},0,"]
    return "".join(f"01-Jan-2024 00:00:00: API:{x}\n" for x in lines)


def ref_iq(n_frames, n_loops, n_tx, n_rx, n_s, seed=0):
    """Reference complex frames ``(frame, loop, slot, rx, sample)`` with distinct int16 values."""
    rng = np.random.default_rng(seed)
    re = rng.integers(-2000, 2000, (n_frames, n_loops, n_tx, n_rx, n_s))
    im = rng.integers(-2000, 2000, (n_frames, n_loops, n_tx, n_rx, n_s))
    re[re == 0] = 1
    im[im == 0] = -1
    return re + 1j * im


def bytes_xwr14(iq, lanes):
    out = bytearray()
    F, L, T, R, S = iq.shape
    for f in range(F):
        for lp in range(L):
            for m in range(T):
                for s in range(S):
                    for lane in range(lanes):
                        out += struct.pack("<h", int(iq[f, lp, m, lane, s].real) if lane < R else 0)
                    for lane in range(lanes):
                        out += struct.pack("<h", int(iq[f, lp, m, lane, s].imag) if lane < R else 0)
    return bytes(out)


def bytes_xwr16(iq, q_first):
    out = bytearray()
    F, L, T, R, S = iq.shape
    for f in range(F):
        for lp in range(L):
            for m in range(T):
                for r in range(R):
                    for k in range(S // 2):
                        x0, x1 = iq[f, lp, m, r, 2 * k], iq[f, lp, m, r, 2 * k + 1]
                        a = (x0.imag, x1.imag) if q_first else (x0.real, x1.real)
                        b = (x0.real, x1.real) if q_first else (x0.imag, x1.imag)
                        out += struct.pack("<4h", int(a[0]), int(a[1]), int(b[0]), int(b[1]))
    return bytes(out)


def physical(iq_slots, tx_order):
    """Slot-ordered reference → the reader's (chirp, physical tx, rx, sample)."""
    out = np.empty_like(iq_slots)
    out[:, :, list(tx_order)] = iq_slots
    return out


@pytest.mark.parametrize("swap", [0, 1])
def test_xwr16_adc_data_bin_byte_exact(tmp_path, swap):
    iq = ref_iq(3, 2, 3, 4, 8)
    (tmp_path / "radar.cfg").write_text(SDK_CFG.format(swap=swap, n_s=8, loops=2))
    (tmp_path / "adc_data.bin").write_bytes(bytes_xwr16(iq, q_first=bool(swap)))
    tr = Dca1000Trace(tmp_path, board="awr1843boost")
    assert tr.n_frames == 3 and tr.family == "xwr16" and tr.iq_order == ("qi" if swap else "iq")
    assert tr.radar.tx_order == (0, 2, 1)
    ref = physical(iq, (0, 2, 1))
    for f in range(3):
        np.testing.assert_array_equal(tr.iq(f), ref[f].astype(np.complex64))
    assert tr.valid.all()
    assert isinstance(tr.raw_words(1), np.memmap)  # frames are views into the mapped file
    opened = open_trace(tmp_path, board="awr1843boost")  # the registry recognises a capture folder
    assert isinstance(opened, Dca1000Trace) and guess_kind(tmp_path) == "dca1000"


@pytest.mark.parametrize("rx_mask, lanes_mask, n_rx, lanes", [(15, 15, 4, 4), (3, 3, 2, 2), (3, 15, 2, 4)])
def test_xwr14_lanes_byte_exact(tmp_path, rx_mask, lanes_mask, n_rx, lanes):
    iq = ref_iq(2, 4, 2, n_rx, 16, seed=1)
    (tmp_path / "cap_LogFile.txt").write_text(studio_log(rx_mask, lanes_mask, loops=4, n_s=16))
    (tmp_path / "cap.bin").write_bytes(bytes_xwr14(iq, lanes))
    tr = Dca1000Trace(tmp_path)
    assert tr.family == "xwr14" and tr.lanes == lanes and tr.radar.iq_shape == (4, 2, n_rx, 16)
    for f in range(2):
        np.testing.assert_array_equal(tr.iq(f), iq[f].astype(np.complex64))


def test_encode_is_the_inverse_of_decode(tmp_path):
    (tmp_path / "radar.cfg").write_text(SDK_CFG.format(swap=1, n_s=8, loops=2))
    from unrio.radar.ticonfig import load_ti_config

    radar = load_ti_config(tmp_path / "radar.cfg", "awr1843boost").radar
    x = physical(ref_iq(1, 2, 3, 4, 8), radar.tx_order)[0]
    for fam in ("xwr14", "xwr16"):
        w = encode_frame(x, fam, "qi", lanes=4, tx_order=radar.tx_order)
        np.testing.assert_array_equal(decode_frame(w, radar, fam, "qi", lanes=4), x.astype(np.complex64))


def test_cli_split_files_are_one_stream(tmp_path):
    iq = ref_iq(5, 2, 3, 4, 8, seed=2)
    data = bytes_xwr16(iq, q_first=True)
    cut = len(data) // 3 + 6  # not a frame boundary
    (tmp_path / "radar.cfg").write_text(SDK_CFG.format(swap=1, n_s=8, loops=2))
    (tmp_path / "adc_data_Raw_0.bin").write_bytes(data[:cut])
    (tmp_path / "adc_data_Raw_1.bin").write_bytes(data[cut:2 * cut])
    (tmp_path / "adc_data_Raw_2.bin").write_bytes(data[2 * cut:])
    tr = Dca1000Trace(tmp_path, board="awr1843boost")
    assert [p.name for p in tr.bin_files] == ["adc_data_Raw_0.bin", "adc_data_Raw_1.bin", "adc_data_Raw_2.bin"]
    ref = physical(iq, (0, 2, 1))
    for f in range(5):
        np.testing.assert_array_equal(tr.iq(f), ref[f].astype(np.complex64))


def test_size_not_whole_frames_names_the_bytes(tmp_path):
    iq = ref_iq(2, 2, 3, 4, 8)
    (tmp_path / "radar.cfg").write_text(SDK_CFG.format(swap=1, n_s=8, loops=2))
    data = bytes_xwr16(iq, True) + b"\x01\x00" * 5
    (tmp_path / "adc_data.bin").write_bytes(data)
    fb = 2 * 3 * 4 * 8 * 4
    with pytest.raises(DatasetError, match=rf"{len(data)} bytes.*{fb}-byte frames.*2 frames \+ 10 bytes"):
        Dca1000Trace(tmp_path, board="awr1843boost")
    tr = Dca1000Trace(tmp_path, board="awr1843boost", allow_partial=True)
    assert tr.n_frames == 2 and tr.skipped == {"partial_last_frame": 1}


def test_lost_packets_mark_frames_invalid(tmp_path):
    iq = ref_iq(6, 2, 3, 4, 8, seed=3)
    data = bytearray(bytes_xwr16(iq, True))
    fb = 2 * 3 * 4 * 8 * 4
    data[2 * fb + 100: 2 * fb + 100 + 300] = bytes(300)  # a zero-filled packet inside frame 2
    data[4 * fb - 200: 4 * fb + 200] = bytes(400)  # one straddling frames 3 and 4
    (tmp_path / "radar.cfg").write_text(SDK_CFG.format(swap=1, n_s=8, loops=2))
    (tmp_path / "adc_data.bin").write_bytes(bytes(data))
    tr = Dca1000Trace(tmp_path, board="awr1843boost", min_zero_run=64)
    assert tr.valid.tolist() == [True, True, False, False, False, True]
    # samples stay in their frame: frame 5 decodes exactly
    np.testing.assert_array_equal(tr.iq(5), physical(iq, (0, 2, 1))[5].astype(np.complex64))


def test_raw_log_out_of_sequence_packets(tmp_path):
    iq = ref_iq(6, 2, 3, 4, 8, seed=4)
    (tmp_path / "radar.cfg").write_text(SDK_CFG.format(swap=1, n_s=8, loops=2))
    (tmp_path / "adc_data.bin").write_bytes(bytes_xwr16(iq, True))
    (tmp_path / "adc_data_Raw_LogFile.csv").write_text(
        "Log mode : Raw\nLVDS lane mode : 2 lane\nRaw Data :\nOut of sequence count - 2\n"
        "Out of sequence seen from 3 to 3\nFirst Packet ID - 1\nNumber of zero filled packets - 0\n")
    log = read_raw_log(tmp_path / "adc_data_Raw_LogFile.csv")
    assert log["out_of_sequence"] == 2 and log["out_of_sequence_from"] == 3 and log["lanes"] == 2
    tr = Dca1000Trace(tmp_path, board="awr1843boost", packet_bytes=512)
    # packet 3 (the third from id 1) covers bytes [1024, 1536) of 768-byte frames: frame 1 only
    assert tr.valid.tolist() == [True, False, True, True, True, True]
    tr = Dca1000Trace(tmp_path, board="awr1843boost", packet_bytes=700)  # bytes [1400, 2100): frames 1 and 2
    assert tr.valid.tolist() == [True, False, False, True, True, True]


def test_zero_runs_match_a_brute_force_scan():
    rng = np.random.default_rng(7)
    for trial in range(40):
        x = rng.integers(1, 5, 3000).astype(np.int16)
        for _ in range(rng.integers(0, 6)):
            a = int(rng.integers(0, 3000))
            x[a:a + int(rng.integers(1, 120))] = 0
        x[rng.random(3000) < 0.02] = 0  # isolated zeros (ADC noise hits 0 now and then)
        m = int(rng.integers(5, 60))
        z = np.concatenate([[0], (x == 0).astype(np.int8), [0]])
        d = np.diff(z)
        starts, ends = np.flatnonzero(d == 1), np.flatnonzero(d == -1)
        ref = [(int(a), int(b)) for a, b in zip(starts, ends, strict=True) if b - a >= m]
        cuts = sorted(rng.choice(np.arange(1, 3000), size=int(rng.integers(0, 4)), replace=False).tolist())
        parts = np.split(x, cuts)
        assert zero_runs(parts, m) == ref, (trial, m, cuts)


def test_time_base_imu_gt_and_calibration(tmp_path):
    iq = ref_iq(40, 2, 3, 4, 8, seed=5)
    (tmp_path / "radar.cfg").write_text(SDK_CFG.format(swap=1, n_s=8, loops=2))
    (tmp_path / "adc_data.bin").write_bytes(bytes_xwr16(iq, True))
    tr = Dca1000Trace(tmp_path, board="awr1843boost")
    burst = 0.5 * 2 * tr.radar.chirp_period_s
    np.testing.assert_allclose(tr.radar_t_s[:3], np.array([0.0, 0.05, 0.1]) + burst)
    # IMU on another epoch: frame 0 is aligned to the first IMU sample (the doctor/calibrate fix the rest)
    t_imu = 1000.0 + np.arange(300) * 0.01
    rows = ["t,ax,ay,az,gx,gy,gz"] + [f"{t:.3f},0,0,9.81,0,0,0.1" for t in t_imu]
    (tmp_path / "imu.csv").write_text("\n".join(rows) + "\n")
    # ground truth: body moving along +x at 0.5 m/s, radar 10 cm ahead of the IMU, yaw-rotated 90°
    tt = 1000.0 + np.arange(0, 3.0, 0.01)
    tum = np.column_stack([tt, 0.5 * (tt - 1000), np.zeros_like(tt), np.zeros_like(tt), np.zeros((tt.size, 3)),
                           np.ones_like(tt)])
    np.savetxt(tmp_path / "gt.tum", tum)
    (tmp_path / "calibration.yaml").write_text(
        "T_body_radar: [[0, -1, 0, 0.1], [1, 0, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]\ntime_offset_s: 0.02\n")
    tr = Dca1000Trace(tmp_path, board="awr1843boost")
    assert len(tr.imu()) == 300 and tr.imu().gyro[0, 2] == pytest.approx(0.1)
    assert tr.radar_t_s[0] == pytest.approx(1000.0 + burst + 0.02)
    assert "first IMU sample" in tr.meta.extra["clock"]
    gt = tr.ground_truth()
    assert len(gt) > 30
    np.testing.assert_allclose(gt.v_radar, np.tile([0.0, -0.5, 0.0], (len(gt), 1)), atol=1e-6)  # body +x = radar −y
    np.testing.assert_allclose(gt.p_world_radar[:, 0], 0.5 * (gt.t_s - 1000) + 0.1, atol=1e-6)
    # a timestamp side file replaces the frame period
    (tmp_path / "timestamps.txt").write_text("\n".join(f"{1000.5 + 0.05 * i:.3f}" for i in range(40)))
    tr = Dca1000Trace(tmp_path, board="awr1843boost")
    assert tr.radar_t_s[0] == pytest.approx(1000.52)
    (tmp_path / "timestamps.txt").write_text("1.0\n2.0\n")
    with pytest.raises(DatasetError, match="expected 40 timestamps"):
        Dca1000Trace(tmp_path, board="awr1843boost")


def test_bad_imu_csv_names_the_line(tmp_path):
    (tmp_path / "radar.cfg").write_text(SDK_CFG.format(swap=1, n_s=8, loops=2))
    (tmp_path / "adc_data.bin").write_bytes(bytes_xwr16(ref_iq(1, 2, 3, 4, 8), True))
    (tmp_path / "imu.csv").write_text("t,ax,ay,az,gx,gy,gz\n0,0,0,9.8,0,0,0\n0.01,0,0,9.8,0,0\n")
    with pytest.raises(DatasetError, match=r"imu.csv:3: expected 7 columns"):
        Dca1000Trace(tmp_path, board="awr1843boost")


def test_missing_family_is_a_clear_error(tmp_path):
    (tmp_path / "radar.cfg").write_text(SDK_CFG.format(swap=1, n_s=8, loops=2))
    (tmp_path / "adc_data.bin").write_bytes(bytes_xwr16(ref_iq(1, 2, 3, 4, 8), True))
    tr = Dca1000Trace(tmp_path)  # SDK cfg without board: AWR1843BOOST assumed, noted
    assert any("assuming the AWR1843BOOST" in n for n in tr.meta.extra["config_notes"])


@pytest.mark.skipif(not (REAL / "realTimeData.bin").is_file(), reason="real capture not in ../shared/realdata")
def test_real_awr1243_capture_range_profile():
    """72 frames × 2 chirps (TX1, TX3) × 4 RX × 79 samples. The scene is a hand moving in front of the radar:
    the frame-to-frame (moving) energy of the range profile must sit at positive beat frequencies (a real
    target, I/Q order right) between 0.4 and 1.2 m; the static spectrum's strongest line is a constant
    negative-frequency tone (a spur, no target can produce it)."""
    tr = Dca1000Trace(REAL)
    assert tr.n_frames == 72 and tr.valid.all() and tr.family == "xwr14" and tr.iq_order == "iq"
    assert tr.radar.iq_shape == (1, 2, 4, 79)
    X = np.stack([tr.iq(i)[0] for i in range(72)])  # (frame, tx, rx, sample)
    X = X - X.mean(-1, keepdims=True)
    S = np.fft.fft(X * np.hanning(79), 128, axis=-1)
    moving = (np.abs(S - S.mean(0, keepdims=True)) ** 2).mean((0, 1, 2))
    rng_m = np.arange(128) * tr.radar.range_resolution_m * 79 / 128
    assert moving[1:64].sum() > 1.5 * moving[65:].sum()
    pk = int(np.argmax(moving[:64]))
    assert 0.4 < rng_m[pk] < 1.2
    static = np.abs(S.mean(0)).mean((0, 1)) ** 2
    assert int(np.argmax(static)) > 64


BAG = REAL.parent / "rio" / "ti_mmwave_rospkg_demo.bag"


@pytest.mark.skipif(not (REAL / "realTimeData.bin").is_file() or not BAG.is_file(), reason="real data not present")
def test_imu_from_a_ros_bag():
    tr = Dca1000Trace(REAL, imu=BAG)
    imu = tr.imu()
    assert len(imu) == 8270 and np.all(np.diff(imu.t_s) > 0)
    assert 9.0 < np.linalg.norm(imu.acc[:50].mean(0)) < 10.5
    assert tr.radar_t_s[0] >= imu.t_s[0]  # aligned to the IMU clock's start
