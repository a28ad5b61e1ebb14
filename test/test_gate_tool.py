"""tools/eval_bundled_model.py: the accuracy gate (what it records, keeps and refuses), the sets, the tables."""
import importlib.util
import pathlib
import sys

import pytest

from dptracker_core.tracker import paths

TOOL = pathlib.Path(__file__).resolve().parent.parent / "tools" / "eval_bundled_model.py"


@pytest.fixture(scope="module")
def tool():
    spec = importlib.util.spec_from_file_location("eval_bundled_model", TOOL)
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module     # its dataclasses look their module up there
    spec.loader.exec_module(module)
    return module


def _metrics(tool, reference: float, reduced: float, path: str) -> dict:
    return {tool.gate_folder("torch:fp32"): {"success": reference}, tool.gate_folder(path): {"success": reduced}}


def test_gate_passes_within_one_point_on_every_set_and_keeps_other_paths(tool):
    previous = {"paths": {"openvino:bf16": {"passed": False, "cpu": "another CPU", "sets": {}}}}
    sets = {"RealDay": _metrics(tool, 42.0, 41.2, "openvino:int8"),
            "Distractor": _metrics(tool, 60.0, 58.9, "openvino:int8")}
    deviations = {"openvino:int8": {"RealDay": 1.5, "Distractor": 2.5}}
    record = tool.gate_record(["openvino:int8"], sets, deviations, previous)
    assert record["paths"]["openvino:bf16"] == previous["paths"]["openvino:bf16"]
    int8 = record["paths"]["openvino:int8"]
    assert not int8["passed"]                           # Distractor lost 1.1 points
    assert int8["sets"]["RealDay"]["delta"] == pytest.approx(-0.8)
    assert int8["sets"]["Distractor"]["mean_box_deviation_px"] == 2.5
    sets["Distractor"] = _metrics(tool, 60.0, 59.5, "openvino:int8")
    assert tool.gate_record(["openvino:int8"], sets, deviations)["paths"]["openvino:int8"]["passed"]


def test_a_bf16_gate_is_refused_on_a_cpu_without_native_bf16(tool, tmp_path, capsys, monkeypatch):
    monkeypatch.setattr(paths, "cpu_flags", lambda: {"avx512f", "avx512_vnni"})
    with pytest.raises(SystemExit) as exit_info:
        tool.main(["--gate", "openvino:bf16", "--work", str(tmp_path)])
    assert exit_info.value.code == 2 and "native bf16" in capsys.readouterr().err
    assert not any(tmp_path.iterdir())


def test_source_held_out_validation_photographs_are_in_no_training_config(tool):
    import yaml

    packages = {pattern.split("/")[0] for pattern in tool.VALIDATION_BACKGROUNDS}
    assert packages and not packages & {pattern.split("/")[0] for pattern in tool.HELD_OUT_BACKGROUNDS}
    for config in (pathlib.Path(tool.REPO) / "config").glob("train*.yaml"):
        for dataset in yaml.safe_load(config.read_text())["data"]["datasets"]:
            used = {pattern.split("/")[0] for pattern in dataset.get("options", {}).get("backgrounds", ())}
            assert not used & packages, f"{config.name} trains on validation photographs {used & packages}"
    assert set(tool.VALIDATION_SETS) >= {"ValPhotoDay", "ValPhotoNight"}
    # The media these sets film are the ones training refuses.
    from dptracker_core.data.real_scenes import evaluation_only

    for pattern in (*tool.VALIDATION_BACKGROUNDS, *tool.HELD_OUT_BACKGROUNDS, *tool.HELD_OUT_OBJECTS):
        assert evaluation_only(pattern), pattern


def test_validation_flights_use_seeds_and_cities_no_training_config_draws(tool):
    import yaml

    flights = set(tool.FLIGHT_SEEDS)
    assert len(flights) == tool.VALIDATION_SETS["ValFlight"]
    for config in (pathlib.Path(tool.REPO) / "config").glob("train*.yaml"):
        for dataset in yaml.safe_load(config.read_text())["data"]["datasets"]:
            if dataset["name"] != "synthetic":
                continue
            options = dataset.get("options", {})
            first, count = options.get("seed", 0), options.get("num_sequences", 1000)
            worlds = options.get("num_worlds", 4)
            # Sequence k has seed first + k and the city first + k % worlds.
            trained = set(range(first, first + count)) | set(range(first, first + min(count, worlds)))
            assert not trained & flights, f"{config.name} trains on validation flights {sorted(trained & flights)[:3]}"


def test_unknown_set_name_is_refused_before_anything_is_written(tool, tmp_path, capsys):
    with pytest.raises(SystemExit) as exit_info:
        tool.main(["--validation", "--sets", "RealDay", "--work", str(tmp_path / "work")])
    assert exit_info.value.code == 2
    assert "no set RealDay" in capsys.readouterr().err and not (tmp_path / "work").exists()


def test_per_sequence_table_gives_the_paired_difference_and_its_standard_error(tool):
    def tracker(values):
        return {"success": sum(values) / len(values), "precision": 0.0,
                "per_sequence": {f"s{k}": {"success": v} for k, v in enumerate(values)}}

    metrics = {"kept": tracker([40.0, 50.0, 60.0]), "new": tracker([42.0, 53.0, 61.0]), "CSRT": tracker([40.0, 50.0, 60.0])}
    mean, spread = tool.paired_difference(metrics, "kept", "new")
    assert mean == pytest.approx(2.0) and spread == pytest.approx(1.0 / 3 ** 0.5)   # differences 2, 3, 1
    assert tool.paired_difference(metrics, "kept", "CSRT") == (0.0, 0.0)
    assert tool.per_sequence_table("ValDay", metrics).splitlines()[-1] == "| **minus kept, mean +- SE** | | +2.0 +- 0.6 | +0.0 +- 0.0 |"


def test_results_of_other_tracker_settings_go_to_their_own_folder(tool):
    assert tool.result_name("kept", ()) == "kept"
    assert tool.result_name("kept", (("size_update_rate", 0.05), ("window_power", 2))) == \
        "kept@size_update_rate=0.05@window_power=2"
