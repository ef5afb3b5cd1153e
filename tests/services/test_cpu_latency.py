"""The PM QoS CPU-latency request: written as a native int, held open, optional."""

from __future__ import annotations

import struct

from services import cpu as cpu_latency


def test_request_writes_the_bound_and_keeps_the_device_open(tmp_path, monkeypatch):
    dev = tmp_path / "cpu_dma_latency"
    dev.write_bytes(b"")
    monkeypatch.setenv("WMM_CPU_LATENCY", "0")
    try:
        assert cpu_latency.hold_cpu_latency(str(dev)) == 0
        assert dev.read_bytes() == struct.pack("i", 0)
        assert len(cpu_latency._held) == 1  # the request lasts while this stays open
        monkeypatch.setenv("WMM_CPU_LATENCY", "20")
        assert cpu_latency.hold_cpu_latency(str(dev)) == 20
    finally:
        cpu_latency.release_all()
    assert cpu_latency._held == []


def test_request_is_optional(tmp_path, monkeypatch):
    monkeypatch.setenv("WMM_CPU_LATENCY", "0")
    assert cpu_latency.hold_cpu_latency(str(tmp_path / "missing")) is None  # no device: run as is
    monkeypatch.setenv("WMM_CPU_LATENCY", "off")
    assert cpu_latency.hold_cpu_latency(str(tmp_path / "missing")) is None
    monkeypatch.setenv("WMM_CPU_LATENCY", "-3")
    assert cpu_latency.hold_cpu_latency(str(tmp_path / "missing")) is None
    assert cpu_latency._held == []
