"""lilac.machine: the processor and settings a timing report and a run's config.json name."""

from pathlib import Path

import torch

from lilac import machine


def write_cpuinfo(tmp_path: Path, model: str, flags: str) -> Path:
    path = tmp_path / "cpuinfo"
    path.write_text(f"processor\t: 0\nmodel name\t: {model}\nflags\t\t: {flags}\n\n"
                    f"processor\t: 1\nmodel name\t: {model}\nflags\t\t: {flags}\n")
    return path


def test_names_the_model_and_whether_it_has_amx(tmp_path):
    with_amx = write_cpuinfo(tmp_path, "Intel(R) Xeon(R) Processor", "fpu sse avx512f amx_bf16 amx_tile")
    assert machine.cpu_model(with_amx) == "Intel(R) Xeon(R) Processor (with AMX-BF16)"
    # A flag that merely contains the name (amx_bf16x is not a real one) does not count.
    without = write_cpuinfo(tmp_path, "AMD EPYC", "fpu sse avx2 amx_bf16x")
    assert machine.cpu_model(without) == "AMD EPYC (without AMX-BF16)"


def test_falls_back_to_the_platform_without_cpuinfo(tmp_path):
    assert machine.cpu_model(tmp_path / "missing")


def test_reports_the_threads_the_timings_used():
    facts = machine.machine_facts(1)
    assert facts["torch_threads"] == 1 and facts["torch"] == torch.__version__ and facts["processor"]
    assert machine.machine_facts()["torch_threads"] == torch.get_num_threads()


def test_every_run_records_the_machine_it_ran_on(tmp_path):
    import json

    from lilac.train import train
    from tests.runs import point_reach_spec, tiny_overrides

    train(point_reach_spec(tmp_path, "sac", "run", tiny_overrides("sac"), total_steps=50))
    recorded = json.loads((tmp_path / "run/config.json").read_text())["machine"]
    assert recorded == machine.machine_facts(1)


def test_names_what_decides_the_rounding_of_a_runs_rows(tmp_path):
    flags = write_cpuinfo(tmp_path, "Intel(R) Xeon(R) Processor",
                          "fpu sse avx2 avx512f avx512_bf16 amx_tile amx_bf16")
    assert machine.vector_extensions(flags) == ["avx2", "avx512f", "avx512_bf16", "amx_tile", "amx_bf16"]
    assert machine.vector_extensions(tmp_path / "missing") == []
    facts = machine.machine_facts(1)
    assert facts["torch_cpu_capability"] == torch.backends.cpu.get_cpu_capability()
    # oneDNN names an instruction set on any x86 machine torch runs on.
    assert facts["onednn_isa"] != "unknown"


def test_names_each_fact_that_decides_the_rounding_and_skips_those_a_record_predates():
    here = machine.machine_facts(1)
    assert machine.rounding_differences(here) == []
    other = {**here, "vector_extensions": ["avx2", "avx512f"], "onednn_isa": "Intel AVX-512"}
    assert machine.rounding_differences(other) == [
        f"vector_extensions ['avx2', 'avx512f'] there, {here['vector_extensions']!r} here",
        f"onednn_isa 'Intel AVX-512' there, {here['onednn_isa']!r} here"]
    # A record from before the instruction-set fields compares its processor only.
    assert machine.rounding_differences({"processor": here["processor"]}) == []


def test_a_run_resumed_on_another_instruction_set_says_so(tmp_path, capsys):
    import json

    from lilac.train import train
    from tests.runs import point_reach_spec, tiny_overrides

    spec = point_reach_spec(tmp_path, "sac", "run", tiny_overrides("sac"), total_steps=50)
    train(spec)
    config = tmp_path / "run/config.json"
    stored = json.loads(config.read_text())
    stored["machine"]["onednn_isa"] = "Intel AVX-512"
    config.write_text(json.dumps(stored))
    capsys.readouterr()
    spec.total_steps = 100
    train(spec, resume=True)
    assert "recorded on another instruction set (onednn_isa 'Intel AVX-512' there" in capsys.readouterr().err
