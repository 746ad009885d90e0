"""TI chirp configurations → :class:`~unrio.radar.config.RadarConfig`.

Two sources, one result (:class:`TiRadarSetup`: the waveform plus what the raw reader needs):

* **mmWave SDK CLI ``.cfg``** (the files the mmWave Demo Visualizer writes; one command per line, ``%``
  comments): ``dfeDataOutputMode 1`` (frame mode; 2 continuous / 3 advanced frames are rejected),
  ``channelCfg rxMask txMask cascading``, ``adcCfg bits(0/1/2 = 12/14/16) fmt(0 real, 1 complex 1x,
  2 complex 2x)``, ``adcbufCfg subFrame fmt(0 complex, 1 real) sampleSwap chanInterleave chirpThreshold``,
  ``profileCfg id startGHz idleµs adcStartµs rampEndµs txPower txPhase slopeMHz/µs txStartµs samples
  ksps hpf1 hpf2 rxGain``, ``chirpCfg start end profile fVar slopeVar idleVar adcVar txMask``,
  ``frameCfg chirpStart chirpEnd loops frames periodMs trigger delayMs``, ``lowPower x adcMode``,
  ``bpmCfg`` (enabled → rejected: BPM-MIMO), ``advFrameCfg``/``subFrameCfg`` (rejected), and the
  optional people-tracking ``antGeometry0/1`` + ``antPhaseRot`` (used as the antenna array).
* **mmWave Studio Lua-API log** (``*_LogFile.txt``, lines ``<date>: API:<Name>,<args>,``) in the device's
  register units: ``ProfileConfig`` start frequency in steps of 3.6 GHz / 2²⁶ = 53.644 Hz (60 GHz
  devices: 2.7 GHz / 2²⁶ = 40.233 Hz), slope in 3.6 GHz·900 / 2²⁶ = 48.279 kHz/µs steps (60 GHz:
  36.211 kHz/µs), idle / ADC-start / ramp-end / TX-start times in 10 ns, ``digOutSampleRate`` in ksps;
  ``FrameConfig`` period in 5 ns steps; ``ChannelConfig txMask,rxMask,cascade``; ``AdcOutConfig
  bits,fmt``; ``DataFmtConfig rxMask,bits,fmt,iqSwap,chInterleave``; ``LaneConfig laneMask``;
  ``select_chip_version,<chip>``. The last occurrence of a command wins (Studio re-sends on each click).

TDM-MIMO model (as :class:`RadarConfig`): each loop fires the chirps ``chirpStart..chirpEnd``, each enabling
exactly one TX; every enabled TX fires once per loop. Anything else names its line in a
:class:`~unrio.errors.FormatError`.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from unrio.errors import FormatError
from unrio.radar.boards import Board, array_from_ti_geometry, board, board_for_chip
from unrio.radar.config import AntennaArray, RadarConfig

#: register LSBs of the 77 GHz (76–81 GHz) and 60 GHz (57–64 GHz) synthesisers
_F_LSB_HZ = {"77": 3.6e9 / 2**26, "60": 2.7e9 / 2**26}
_SLOPE_LSB_HZ_PER_S = {"77": 3.6e9 * 900 / 2**26 * 1e6, "60": 2.7e9 * 900 / 2**26 * 1e6}


@dataclass(frozen=True)
class TiRadarSetup:
    """A parsed TI configuration.

    ``radar``: the waveform (antenna from the board / ``antGeometry`` / chip default). ``tx_enabled`` and
    ``rx_enabled``: 0-based device channels in use (``TX1`` = 0). ``iq_order``: ``"iq"`` when the first
    16-bit word of each pair is I, ``"qi"`` when it is Q (SDK ``adcbufCfg`` sampleSwap = 1, Studio
    ``DataFmtConfig`` iqSwap = 1). ``lanes``: LVDS lanes (None if not stated). ``n_frames``: 0 = infinite.
    ``board``: the board whose layout (and phase flips) the antenna came from, if any.
    """

    radar: RadarConfig
    source: Path
    kind: str  # "sdk-cfg" | "studio-log"
    chip: str | None
    tx_enabled: tuple[int, ...]
    rx_enabled: tuple[int, ...]
    adc_bits: int
    iq_order: str
    lanes: int | None
    n_frames: int
    board: Board | None = None
    phase: np.ndarray | None = None
    notes: tuple[str, ...] = field(default_factory=tuple)

    @property
    def family(self) -> str | None:
        """DCA1000 raw layout family (``xwr14`` / ``xwr16``) from the board or chip, or None."""
        if self.board is not None:
            return self.board.family
        b = board_for_chip(self.chip)
        return b.family if b is not None else None


def _mask_bits(mask: int) -> tuple[int, ...]:
    return tuple(i for i in range(16) if (mask >> i) & 1)


def _antenna(where: Path, bd: Board | None, chip: str | None, tx: tuple[int, ...], rx: tuple[int, ...],
             geometry: tuple[list[int], list[int]] | None, notes: list[str]
             ) -> tuple[AntennaArray, Board | None, np.ndarray | None]:
    if geometry is not None and bd is None:
        try:
            arr = array_from_ti_geometry(geometry[0], geometry[1], len(tx), len(rx), name=f"{where.name}:antGeometry")
        except Exception as exc:
            raise FormatError(f"{where}: field 'antGeometry0/1': {exc}") from exc
        return arr, None, None
    if bd is None:
        bd = board_for_chip(chip)
        if bd is None:
            bd = board("awr1843boost")
            notes.append(f"no board given and chip {chip!r} unknown: assuming the AWR1843BOOST layout "
                         f"(pass board=... for correct angles)")
    if max(tx) >= bd.n_tx or max(rx) >= bd.n_rx:
        raise FormatError(f"{where}: field 'tx/rx enable mask': board '{bd.name}' has {bd.n_tx} TX / {bd.n_rx} RX, "
                          f"config enables TX {[t + 1 for t in tx]} / RX {[r + 1 for r in rx]}")
    return bd.array(tx, rx), bd, bd.phase_flips(tx, rx)


def _tdm_order(where: str, chirps: list[tuple[int, int]], tx: tuple[int, ...]) -> tuple[int, ...]:
    """Chirp TX masks of one loop → ``tx_order`` (indices into the enabled-TX list)."""
    order = []
    for idx, mask in chirps:
        bits = _mask_bits(mask)
        if len(bits) != 1:
            raise FormatError(f"{where}: chirp {idx}: field 'txEnable': expected exactly one TX per chirp (TDM-MIMO), "
                              f"found mask {mask} (TX {[b + 1 for b in bits]}); simultaneous TX / beamforming "
                              f"is not supported")
        if bits[0] not in tx:
            raise FormatError(f"{where}: chirp {idx}: field 'txEnable': TX{bits[0] + 1} is not enabled in the channel "
                              f"config (enabled: {[t + 1 for t in tx]})")
        order.append(tx.index(bits[0]))
    if sorted(order) != list(range(len(tx))):
        raise FormatError(f"{where}: field 'chirpCfg/frameCfg': expected each enabled TX "
                          f"{[t + 1 for t in tx]} exactly once per loop, found the TX sequence "
                          f"{[tx[o] + 1 for o in order]}")
    return tuple(order)


# ---- mmWave SDK .cfg ------------------------------------------------------------------------------------
def parse_sdk_cfg(path: str | Path, board_name: str | None = None, name: str | None = None) -> TiRadarSetup:
    """Parse a mmWave SDK CLI ``.cfg`` (module docstring) → :class:`TiRadarSetup`."""
    path = Path(path)
    if not path.is_file():
        raise FormatError(f"{path}: TI .cfg not found")
    cmds: dict[str, list[tuple[int, list[str]]]] = {}
    for lineno, raw in enumerate(path.read_text(errors="replace").splitlines(), 1):
        line = raw.split("%", 1)[0].strip()
        if not line:
            continue
        parts = line.split()
        cmds.setdefault(parts[0], []).append((lineno, parts[1:]))

    def where(lineno: int) -> str:
        return f"{path}:{lineno}"

    def nums(cmd: str, lineno: int, args: list[str], n: int, ints: tuple[int, ...] = ()) -> list[float]:
        if len(args) < n:
            raise FormatError(f"{where(lineno)}: field '{cmd}': expected {n} values, found {len(args)} ({args})")
        try:
            return [int(a) if i in ints else float(a) for i, a in enumerate(args[:n])]
        except ValueError as exc:
            raise FormatError(f"{where(lineno)}: field '{cmd}': expected numbers, found {args}") from exc

    def last(cmd: str, required: bool = True) -> tuple[int, list[str]] | None:
        if cmd not in cmds:
            if required:
                raise FormatError(f"{path}: field '{cmd}': expected a '{cmd}' line, found none")
            return None
        return cmds[cmd][-1]

    for cmd in ("advFrameCfg", "subFrameCfg"):
        if cmd in cmds:
            raise FormatError(f"{where(cmds[cmd][0][0])}: field '{cmd}': advanced frames are not supported "
                              f"(use dfeDataOutputMode 1 with frameCfg)")
    ent = last("dfeDataOutputMode", required=False)
    if ent is not None:
        mode = nums("dfeDataOutputMode", ent[0], ent[1], 1, (0,))[0]
        if mode != 1:
            raise FormatError(f"{where(ent[0])}: field 'dfeDataOutputMode': expected 1 (frame mode), found {mode} "
                              f"({'continuous' if mode == 2 else 'advanced frames' if mode == 3 else 'unknown'}; "
                              f"not supported)")
    for lineno, args in cmds.get("bpmCfg", []):
        if len(args) >= 2 and args[1] not in ("0",):
            raise FormatError(f"{where(lineno)}: field 'bpmCfg': BPM-MIMO (enabled = {args[1]}) is not supported; "
                              f"use TDM-MIMO (bpmCfg ... 0 ...)")
    notes: list[str] = []
    ln, a = last("channelCfg")
    rx_mask, tx_mask = nums("channelCfg", ln, a, 2, (0, 1))
    if len(a) >= 3 and a[2] not in ("0",):
        raise FormatError(f"{where(ln)}: field 'channelCfg cascading': expected 0, found {a[2]} (cascade not supported)")
    rx, tx = _mask_bits(int(rx_mask)), _mask_bits(int(tx_mask))
    if not rx or not tx:
        raise FormatError(f"{where(ln)}: field 'channelCfg': expected non-zero RX and TX masks, found {rx_mask} / {tx_mask}")
    ln, a = last("adcCfg")
    bits_code, fmt = nums("adcCfg", ln, a, 2, (0, 1))
    if fmt == 0:
        raise FormatError(f"{where(ln)}: field 'adcCfg adcOutputFmt': real-only ADC data (0) is not supported; "
                          f"expected 1 (complex 1x) or 2 (complex 2x)")
    adc_bits = {0: 12, 1: 14, 2: 16}.get(int(bits_code))
    if adc_bits is None:
        raise FormatError(f"{where(ln)}: field 'adcCfg numADCBits': expected 0/1/2 (12/14/16 bit), found {bits_code}")
    iq_order = "qi"
    ent = last("adcbufCfg", required=False)
    if ent is not None:
        vals = nums("adcbufCfg", ent[0], ent[1], 3, (0, 1, 2))
        if vals[1] == 1:
            raise FormatError(f"{where(ent[0])}: field 'adcbufCfg adcOutputFmt': real-only (1) is not supported; "
                              f"expected 0 (complex)")
        iq_order = "qi" if vals[2] == 1 else "iq"
    else:
        notes.append("no adcbufCfg line: assuming sampleSwap = 1 (Q first), the SDK default")
    profiles = {}
    for lineno, args in cmds.get("profileCfg", []):
        v = nums("profileCfg", lineno, args, 11, (0, 9))
        profiles[int(v[0])] = (lineno, v)
    if not profiles:
        raise FormatError(f"{path}: field 'profileCfg': expected a 'profileCfg' line, found none")
    ln, a = last("frameCfg")
    c0, c1, loops, frames = (int(x) for x in nums("frameCfg", ln, a, 5, (0, 1, 2, 3))[:4])
    period_ms = nums("frameCfg", ln, a, 5)[4]
    chirp_tx: dict[int, tuple[int, int, int]] = {}  # chirp index → (mask, profile, line)
    for lineno, args in cmds.get("chirpCfg", []):
        v = nums("chirpCfg", lineno, args, 8, (0, 1, 2, 7))
        if any(float(x) != 0.0 for x in v[3:7]):
            notes.append(f"{where(lineno)}: chirpCfg start-frequency/slope/idle/ADC-start variations ignored")
        for c in range(int(v[0]), int(v[1]) + 1):
            chirp_tx[c] = (int(v[7]), int(v[2]), lineno)
    missing = [c for c in range(c0, c1 + 1) if c not in chirp_tx]
    if missing:
        raise FormatError(f"{where(ln)}: field 'frameCfg': chirps {missing} have no chirpCfg line")
    used = {chirp_tx[c][1] for c in range(c0, c1 + 1)}
    if len(used) != 1:
        raise FormatError(f"{where(ln)}: field 'chirpCfg profileId': expected one profile for all chirps of the frame, "
                          f"found {sorted(used)} (multi-profile frames not supported)")
    pid = used.pop()
    if pid not in profiles:
        raise FormatError(f"{where(chirp_tx[c0][2])}: field 'chirpCfg profileId': profile {pid} has no profileCfg line")
    pln, p = profiles[pid]
    tx_order = _tdm_order(str(path), [(c, chirp_tx[c][0]) for c in range(c0, c1 + 1)], tx)
    ent = last("lowPower", required=False)
    if ent is not None and len(ent[1]) >= 2 and ent[1][1] == "1":
        notes.append(f"{where(ent[0])}: low-power ADC mode")
    bd = board(board_name) if board_name else None
    geometry = None
    if "antGeometry0" in cmds and "antGeometry1" in cmds:
        g0 = [int(float(x)) for x in cmds["antGeometry0"][-1][1]]
        g1 = [int(float(x)) for x in cmds["antGeometry1"][-1][1]]
        geometry = (g0[: len(tx) * len(rx)], g1[: len(tx) * len(rx)])
    antenna, used_board, phase = _antenna(path, bd, None, tx, rx, geometry, notes)
    if geometry is not None and bd is None and "antPhaseRot" in cmds:
        rot = [float(x) for x in cmds["antPhaseRot"][-1][1]][: len(tx) * len(rx)]
        phase = np.asarray(rot, dtype=np.float32).reshape(len(tx), len(rx))
    f0_ghz, idle_us, adc_us, ramp_us = p[1], p[2], p[3], p[4]
    slope_mhz_us, n_samples, ksps = p[7], int(p[9]), p[10]
    try:
        radar = RadarConfig(
            name=name or path.stem, start_frequency_hz=f0_ghz * 1e9, frequency_slope_hz_per_s=slope_mhz_us * 1e12,
            adc_sample_rate_hz=ksps * 1e3, samples_per_chirp=n_samples, chirp_loops=loops, tx_order=tx_order,
            rx_count=len(rx), idle_time_s=idle_us * 1e-6, ramp_end_time_s=ramp_us * 1e-6,
            adc_start_time_s=adc_us * 1e-6, frame_period_s=period_ms * 1e-3, antenna=antenna)
    except Exception as exc:
        raise FormatError(f"{where(pln)}: profileCfg/frameCfg give an invalid waveform ({exc})") from exc
    if int(fmt) == 2:
        notes.append("complex 2x ADC output: read as complex samples")
    return TiRadarSetup(radar=radar, source=path, kind="sdk-cfg", chip=None, tx_enabled=tx, rx_enabled=rx,
                        adc_bits=adc_bits, iq_order=iq_order, lanes=None, n_frames=frames, board=used_board,
                        phase=phase, notes=tuple(notes))


# ---- mmWave Studio Lua-API log --------------------------------------------------------------------------
_API = re.compile(r"API:\s*([A-Za-z_]+)\s*,(.*)$")


def parse_studio_log(path: str | Path, board_name: str | None = None, band: str | None = None,
                     name: str | None = None) -> TiRadarSetup:
    """Parse a mmWave Studio ``*_LogFile.txt`` (module docstring) → :class:`TiRadarSetup`.

    ``band``: ``"77"`` or ``"60"`` (register LSBs); default from the chip (xWR68xx → 60) else 77.
    """
    path = Path(path)
    if not path.is_file():
        raise FormatError(f"{path}: mmWave Studio log not found")
    api: dict[str, tuple[int, list[str]]] = {}
    chirps: dict[int, tuple[int, int, list[str]]] = {}
    for lineno, raw in enumerate(path.read_text(errors="replace").splitlines(), 1):
        m = _API.search(raw)
        if not m:
            continue
        cmd, args = m.group(1), [s.strip() for s in m.group(2).split(",")]
        while args and args[-1] == "":
            args.pop()
        if cmd == "ChirpConfig":
            try:
                c0, c1 = int(args[0]), int(args[1])
            except (IndexError, ValueError) as exc:
                raise FormatError(f"{path}:{lineno}: field 'ChirpConfig': expected start,end,… found {args}") from exc
            for c in range(c0, c1 + 1):
                chirps[c] = (lineno, c, args)
        else:
            api[cmd] = (lineno, args)

    def get(cmd: str, n: int) -> tuple[int, list[int]]:
        if cmd not in api:
            raise FormatError(f"{path}: field '{cmd}': expected an 'API:{cmd}' line, found none")
        lineno, args = api[cmd]
        if len(args) < n:
            raise FormatError(f"{path}:{lineno}: field '{cmd}': expected ≥ {n} values, found {len(args)} ({args})")
        try:
            return lineno, [int(float(x)) for x in args[:n]]
        except ValueError as exc:
            raise FormatError(f"{path}:{lineno}: field '{cmd}': expected integers, found {args}") from exc

    notes: list[str] = []
    chip = api["select_chip_version"][1][0] if "select_chip_version" in api and api["select_chip_version"][1] else None
    if band is None:
        band = "60" if chip and "68" in chip else "77"
    if band not in _F_LSB_HZ:
        raise FormatError(f"{path}: field 'band': expected '77' or '60', found {band!r}")
    ln, (tx_mask, rx_mask) = get("ChannelConfig", 2)
    tx, rx = _mask_bits(tx_mask), _mask_bits(rx_mask)
    if not tx or not rx:
        raise FormatError(f"{path}:{ln}: field 'ChannelConfig': expected non-zero TX and RX masks, found "
                          f"{tx_mask} / {rx_mask}")
    ln, (bits_code, fmt) = get("AdcOutConfig", 2)
    if fmt == 0:
        raise FormatError(f"{path}:{ln}: field 'AdcOutConfig format': real-only ADC data (0) is not supported; "
                          f"expected 1 (complex 1x) or 2 (complex 2x)")
    adc_bits = {0: 12, 1: 14, 2: 16}.get(bits_code)
    if adc_bits is None:
        raise FormatError(f"{path}:{ln}: field 'AdcOutConfig bits': expected 0/1/2 (12/14/16 bit), found {bits_code}")
    iq_order = "iq"
    if "DataFmtConfig" in api:
        _, v = get("DataFmtConfig", 4)
        iq_order = "qi" if v[3] == 1 else "iq"
    lanes = None
    if "LaneConfig" in api:
        _, (lane_mask,) = get("LaneConfig", 1)
        lanes = len(_mask_bits(lane_mask))
    pln, p = get("ProfileConfig", 11)
    if "FrameConfig" not in api:
        if "AdvancedFrameConfig" in api:
            raise FormatError(f"{path}:{api['AdvancedFrameConfig'][0]}: field 'AdvancedFrameConfig': advanced frames "
                              f"are not supported (configure a plain frame: ar1.FrameConfig)")
        get("FrameConfig", 5)
    fln, fr = get("FrameConfig", 5)
    if "AdvancedFrameConfig" in api:
        notes.append(f"{path}:{api['AdvancedFrameConfig'][0]}: AdvancedFrameConfig ignored; FrameConfig "
                     f"(line {fln}) used")
    c0, c1, n_frames, loops, period_5ns = fr[:5]
    missing = [c for c in range(c0, c1 + 1) if c not in chirps]
    if missing:
        raise FormatError(f"{path}:{fln}: field 'FrameConfig': chirps {missing} have no ChirpConfig line")
    seq = []
    for c in range(c0, c1 + 1):
        lineno, _, args = chirps[c]
        try:
            prof, mask = int(args[2]), int(args[7])
        except (IndexError, ValueError) as exc:
            raise FormatError(f"{path}:{lineno}: field 'ChirpConfig': expected 8+ values, found {args}") from exc
        if prof != p[0]:
            raise FormatError(f"{path}:{lineno}: field 'ChirpConfig profileId': expected {p[0]} (the ProfileConfig "
                              f"line {pln}), found {prof}")
        seq.append((c, mask))
    tx_order = _tdm_order(str(path), seq, tx)
    bd = board(board_name) if board_name else None
    antenna, used_board, phase = _antenna(path, bd, chip, tx, rx, None, notes)
    f_lsb, s_lsb = _F_LSB_HZ[band], _SLOPE_LSB_HZ_PER_S[band]
    # ProfileConfig: id, startFreqConst, idle(10 ns), adcStart(10 ns), rampEnd(10 ns), txPower, txPhase,
    # slopeConst, txStart(10 ns), numAdcSamples, digOutSampleRate(ksps), hpf1, hpf2, rxGain, …
    slope_const = p[7] if p[7] < 2**15 else p[7] - 2**16  # int16 register
    try:
        radar = RadarConfig(
            name=name or path.stem, start_frequency_hz=p[1] * f_lsb, frequency_slope_hz_per_s=slope_const * s_lsb,
            adc_sample_rate_hz=p[10] * 1e3, samples_per_chirp=p[9], chirp_loops=loops, tx_order=tx_order,
            rx_count=len(rx), idle_time_s=p[2] * 10e-9, ramp_end_time_s=p[4] * 10e-9,
            adc_start_time_s=p[3] * 10e-9, frame_period_s=period_5ns * 5e-9, antenna=antenna)
    except Exception as exc:
        raise FormatError(f"{path}:{pln}: ProfileConfig/FrameConfig give an invalid waveform ({exc})") from exc
    return TiRadarSetup(radar=radar, source=path, kind="studio-log", chip=chip, tx_enabled=tx, rx_enabled=rx,
                        adc_bits=adc_bits, iq_order=iq_order, lanes=lanes, n_frames=n_frames, board=used_board,
                        phase=phase, notes=tuple(notes))


def load_ti_config(path: str | Path, board_name: str | None = None) -> TiRadarSetup:
    """A ``.cfg`` (SDK) or ``*_LogFile.txt`` / ``.lua`` log (Studio), told apart by content."""
    path = Path(path)
    if not path.is_file():
        raise FormatError(f"{path}: TI radar configuration not found (expected a mmWave SDK .cfg or a mmWave "
                          f"Studio *_LogFile.txt)")
    text = path.read_text(errors="replace")
    if "API:" in text:
        return parse_studio_log(path, board_name)
    if re.search(r"^\s*profileCfg\b", text, re.M):
        return parse_sdk_cfg(path, board_name)
    raise FormatError(f"{path}: expected a mmWave SDK .cfg (profileCfg …) or a mmWave Studio log (API:ProfileConfig,"
                      f" …), found neither")
