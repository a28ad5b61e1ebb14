"""The default inference path (backend/precision "auto"): fastest first, reduced precision only where the
CPU has native bf16 and the weights passed their accuracy gate."""
import json

import pytest

from dptracker_core.tracker.paths import choose_path, gate_path

BF16_CPU = {"avx512f", "avx512_bf16", "amx_bf16"}


def write_gate(checkpoint, passed):
    gate_path(checkpoint).write_text(json.dumps({"paths": {"openvino:bf16": {"passed": passed}}}))


def test_bf16_needs_a_passed_gate_and_a_bf16_cpu(tmp_path):
    checkpoint = tmp_path / "w.pth"
    checkpoint.write_bytes(b"")
    no_gate = choose_path(checkpoint, flags=BF16_CPU)
    assert (no_gate.backend, no_gate.precision) == ("openvino", "fp32")
    assert "no passed accuracy gate in w.gate.json" in no_gate.reason
    write_gate(checkpoint, passed=False)
    assert choose_path(checkpoint, flags=BF16_CPU).precision == "fp32"
    write_gate(checkpoint, passed=True)
    gated = choose_path(checkpoint, flags=BF16_CPU)
    assert (gated.backend, gated.precision) == ("openvino", "bf16")
    assert gated.reason == "fastest path that passed the accuracy gate"
    without_bf16 = choose_path(checkpoint, flags={"avx512f"})
    assert without_bf16.precision == "fp32" and "no native bf16 on this CPU" in without_bf16.reason


def test_explicit_settings_win_and_partial_auto_stays_within_them(tmp_path):
    checkpoint = tmp_path / "w.pth"
    write_gate(checkpoint, passed=True)
    explicit = choose_path(checkpoint, "torch", "bf16", flags=BF16_CPU)
    assert (explicit.backend, explicit.precision, explicit.reason) == ("torch", "bf16", "as configured")
    torch_auto = choose_path(checkpoint, "torch", "auto", flags=BF16_CPU)
    assert (torch_auto.backend, torch_auto.precision) == ("torch", "fp32")
    assert choose_path(checkpoint, "auto", "fp32", flags=BF16_CPU).backend == "openvino"
    cuda = choose_path(checkpoint, device="cuda", flags=BF16_CPU)
    assert (cuda.backend, cuda.precision) == ("torch", "fp32")
    with pytest.raises(ValueError, match="no inference path fits"):
        choose_path(checkpoint, "auto", "fp16", flags=BF16_CPU)   # no measured fp16 path to pick
