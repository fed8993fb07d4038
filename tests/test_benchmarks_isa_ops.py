"""benchmarks/isa_ops.py: each dispatch setting moves only the operations its library runs."""

import json
import sys
from pathlib import Path

sys.path.append(str(Path(__file__).resolve().parents[1] / "benchmarks"))

import isa_ops  # noqa: E402


def test_fingerprints_are_the_same_bits_twice_in_one_process():
    first = isa_ops.fingerprints()
    assert set(first) == set(isa_ops.OPERATIONS)
    assert isa_ops.fingerprints() == first


def test_only_onednn_s_lstm_moves_with_onednn_s_instruction_set(tmp_path, monkeypatch, capsys):
    monkeypatch.setattr(isa_ops, "SETTINGS", {"as found": {},
                                              "ONEDNN_MAX_CPU_ISA=SSE41": {"ONEDNN_MAX_CPU_ISA": "SSE41"}})
    monkeypatch.setattr(sys, "argv", ["isa_ops.py", "--out", str(tmp_path / "isa.json")])
    isa_ops.main()
    record = json.loads((tmp_path / "isa.json").read_text())
    # The generic SSE4.1 kernels round oneDNN's fused LSTM differently from any vector machine's; no other
    # operation runs on oneDNN.
    assert record["moved"] == {"ONEDNN_MAX_CPU_ISA=SSE41": ["LSTM (oneDNN enabled, as torch runs it)"]}
    assert "ONEDNN_MAX_CPU_ISA=SSE41: LSTM (oneDNN enabled" in capsys.readouterr().out
