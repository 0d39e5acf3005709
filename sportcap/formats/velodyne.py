"""Velodyne recordings: a pcap (or pcapng) of the sensor's 1206-byte UDP data packets.

Decoding is velodyne-decoder's (`StreamDecoder`, its bundled calibrations, sweeps cut at the
decoder's cut angle); dpkt reads the capture (Ethernet, Linux cooked or raw IP link layers), so
pcapng files and captures holding several sensors read too. Position packets (512 bytes) and
other traffic are skipped.

The model is the packets' own factory byte (HDL-32E, VLP-16 or Puck LITE, Puck Hi-Res, VLP-32C,
VLS-128 or Alpha Prime), checked against the packet period: early VLP-16 firmware wrote HDL-32E's
byte (0x21), and decoding a VLP-16 with HDL-32E's 32-beam geometry gives wrong points, so a
"HDL-32E" whose single-return packets come every 1.33 ms (24 VLP-16 firings of 55.3 us, where an
HDL-32E's come every 0.55 ms) is decoded as the VLP-16 it is, and reported.

Each sweep becomes one SensorFrame named after the model (`vlp16`, `vlp16_hires`, `vlp32c`,
`hdl32e`, `vls128`;
`<model>_<source address>` when the capture holds several sensors):

- points: every return the decoder keeps (0.1 to 200 m), SENSOR frame (Velodyne's: x forward,
  y left, z up), metres, float32; in dual-return mode both returns.
- intensity: the calibrated reflectivity byte, 0-255; ring: the laser's index by elevation
  (0 = lowest), as the ROS driver numbers it.
- stamp_ns: the sweep's first packet, on the sensor's clock (its microseconds past the hour, the
  hour taken from the capture's clock); time_offset_ns: each firing's time after it.

Velodyne packets carry no pose: the venue pose comes from a calibration file.
"""

from __future__ import annotations

import os
import struct
from collections.abc import Iterator

import numpy as np

from sportcap.errors import InputError
from sportcap.formats.source import (
    LogSource,
    Report,
    capture_damage,
    reporter,
    sensor_name,
)
from sportcap.records import SensorFrame

PACKET_SIZE = 1206
_FACTORY_BYTE = 1205
_RETURN_BYTE = 1204
_DUAL = 0x39
# factory byte -> (velodyne-decoder model name, sensor name)
_MODELS = {  # the ids velodyne-decoder checks packets against (Puck LITE shares VLP-16's)
    0x21: ("HDL32E", "hdl32e"),
    0x22: ("VLP16", "vlp16"),
    0x24: ("PuckHiRes", "vlp16_hires"),
    0x28: ("VLP32C", "vlp32c"),
    0xA1: ("VLS128", "vls128"),
}
_VLP16_PACKET_S = 24 * 55.296e-6  # a VLP-16 packet: 12 blocks of two 16-laser firing sequences
_HDL32_PACKET_S = 12 * 46.08e-6  # an HDL-32E packet: 12 firings of 32 lasers
_PROBE = 200  # packets looked at to tell the model and the sources


def _vd():
    try:
        import velodyne_decoder
    except ImportError as e:
        raise InputError(f"reading Velodyne pcaps needs velodyne-decoder ({e})") from None
    return velodyne_decoder


def _udp_payloads(path: str, report: Report) -> Iterator[tuple[float, tuple, bytes]]:
    """(capture time s, (source address, destination port), payload) of each UDP packet."""
    import dpkt

    with open(path, "rb") as f:
        try:
            cap = dpkt.pcap.Reader(f)
        except ValueError:
            f.seek(0)
            try:
                cap = dpkt.pcapng.Reader(f)
            except ValueError as e:
                raise InputError(f"{path}: not a pcap or pcapng capture ({e})") from None
        link = cap.datalink()
        layer = {dpkt.pcap.DLT_EN10MB: dpkt.ethernet.Ethernet, dpkt.pcap.DLT_LINUX_SLL: dpkt.sll.SLL}.get(link)
        raw_ip = link in (dpkt.pcap.DLT_RAW, 228, 12)  # raw IPv4 (LINKTYPE_RAW, IPV4, OpenBSD's 12)
        if layer is None and not raw_ip:
            raise InputError(f"{path}: capture link type {link} is not Ethernet, Linux cooked or raw IP")
        n = 0
        try:
            for stamp, buf in cap:
                n += 1
                try:
                    ip = dpkt.ip.IP(buf) if raw_ip else layer(buf).data
                except (dpkt.UnpackError, struct.error):
                    continue
                udp = getattr(ip, "data", None)
                if not isinstance(udp, dpkt.udp.UDP):
                    continue
                src = ip.src if isinstance(ip.src, bytes) else b""
                yield float(stamp), (src, udp.dport), bytes(udp.data)
        except (dpkt.NeedData, dpkt.UnpackError, struct.error, ValueError) as e:
            report("truncated", f"truncated after {n} packets ({type(e).__name__}: {e})")


def _address(key: tuple) -> str:
    src, port = key
    ip = ".".join(str(b) for b in src) if len(src) == 4 else src.hex()
    return f"{ip}:{port}"


def classify(factory: int, packet_period_s: float | None, dual: bool) -> tuple[str, str, int | None]:
    """(velodyne-decoder model name, sensor name, factory byte to decode with or None) of a
    source's packets: the factory byte's model, or VLP-16 for an early VLP-16 writing HDL-32E's."""
    model, name = _MODELS[factory]
    if (
        factory == 0x21
        and packet_period_s is not None
        and not dual
        and abs(packet_period_s - _VLP16_PACKET_S) < 0.25 * (_VLP16_PACKET_S - _HDL32_PACKET_S)
    ):
        return "VLP16", "vlp16", 0x22
    return model, name, None


def packet_period_s(device_us) -> float | None:
    """Median period of packets from their microseconds-past-the-hour stamps (bytes 1200-1203)."""
    dt = np.diff(np.asarray(device_us, np.int64))
    dt = dt[(dt > 0) & (dt < 10_000)]  # not across the hour's wrap
    return float(np.median(dt)) * 1e-6 if len(dt) else None


def device_us(data) -> int:
    return struct.unpack_from("<I", data, 1200)[0]


def known_packet(data) -> bool:
    return len(data) == PACKET_SIZE and data[_FACTORY_BYTE] in _MODELS


def with_factory(data, factory: int | None) -> bytes:
    """The packet as the decoder must see it: the decoder checks the factory byte against the model."""
    data = bytes(data)
    return data if factory is None else data[:_FACTORY_BYTE] + bytes([factory])


def config(vd, model: str):
    return vd.Config(model=getattr(vd.Model, model), timestamp_first_packet=True)


def fix_message(address: str, period_s: float) -> str:
    return (
        f"{address}: packets say HDL-32E but come every {period_s * 1e3:.2f} ms, as a VLP-16's do "
        "(an HDL-32E's come every 0.55 ms); decoded as the VLP-16 it is"
    )


class _Stream:
    """One sensor's packets: its model, name and decoder."""

    def __init__(self, vd, key, factory: int, period_s: float | None, dual: bool):
        self.key = key
        self.model, self.name, self.fix_factory = classify(factory, period_s, dual)
        self.decoder = vd.StreamDecoder(config(vd, self.model))

    def decode(self, stamp: float, data: bytes):
        return self.decoder.decode(stamp, with_factory(data, self.fix_factory), True)


def _probe(path: str) -> dict:
    """Per source: (factory byte, median packet period on the sensor's clock, dual return)."""
    seen: dict[tuple, list] = {}
    count = 0
    for _stamp, key, data in _udp_payloads(path, lambda kind, text: None):
        if not known_packet(data):
            continue
        seen.setdefault(key, []).append((device_us(data), data[_FACTORY_BYTE], data[_RETURN_BYTE]))
        count += 1
        if count >= _PROBE:
            break
    return {
        key: (rows[0][1], packet_period_s([r[0] for r in rows]), rows[0][2] == _DUAL) for key, rows in seen.items()
    }


def _names(streams: dict) -> None:
    if len(streams) > 1:
        for s in streams.values():
            s.name = sensor_name(f"{s.name}_{_address(s.key)}")


def to_frame(name: str, result, clock: str = "device") -> SensorFrame:
    """A decoder's (TimePair, PCL-struct points) as a SensorFrame stamped on `clock` (device: the
    sensor's; host: the packets' capture or ROS stamps)."""
    stamp, pts = result
    t = pts["time"].astype(np.float64)
    t0 = float(t.min()) if len(t) else 0.0  # 0 with timestamp_first_packet; kept exact either way
    stamp_ns = round((getattr(stamp, clock) + t0) * 1e9)
    xyz = np.stack([pts["x"], pts["y"], pts["z"]], axis=1)
    return SensorFrame(
        name, stamp_ns, xyz, pts["intensity"], np.round((t - t0) * 1e9).astype(np.uint32), pts["ring"]
    )


def sweeps(path: str, on_error: Report | None = None) -> Iterator[SensorFrame]:
    """Stream the sweeps of a Velodyne capture in packet order (each sensor's sweeps in time order)."""
    vd = _vd()
    report = reporter(path, on_error)
    probe = _probe(path)
    streams = {k: _Stream(vd, k, *v) for k, v in probe.items()}
    _names(streams)
    for s in streams.values():
        if s.fix_factory is not None:
            report("model_fixed", fix_message(_address(s.key), probe[s.key][1]))
    n = 0
    for stamp, key, data in _udp_payloads(path, report):
        s = streams.get(key)
        if s is None or len(data) != PACKET_SIZE:
            continue
        try:
            result = s.decode(stamp, data)
        except RuntimeError as e:  # a packet of another model from the same source: damage
            report("undecodable", f"{_address(key)}: undecodable packet skipped ({e})")
            continue
        if result is not None:
            n += 1
            yield to_frame(s.name, result)
    for s in streams.values():
        result = s.decoder.finish(True)
        if result is not None and len(result[1]):
            n += 1
            yield to_frame(s.name, result)
    damage = capture_damage(path)
    if damage:
        report("truncated", damage)
    if n == 0:
        report("no_sweeps", "no Velodyne sweep decoded")


def is_velodyne(path: str) -> bool:
    """Whether the capture's UDP traffic holds Velodyne data packets."""
    return bool(_probe(path))


def open_log(path: str | os.PathLike) -> LogSource:
    vd = _vd()
    path = os.fspath(path)
    probe = _probe(path)
    if not probe:
        raise InputError(
            f"{path}: a capture without Velodyne data packets (1206-byte UDP payloads with a known model byte)"
        )
    streams = {k: _Stream(vd, k, *v) for k, v in probe.items()}
    _names(streams)
    return LogSource(
        path, "Velodyne pcap", lambda on_error: sweeps(path, on_error), tuple(s.name for s in streams.values())
    )
