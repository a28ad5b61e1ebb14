"""dptracker_core.eval.bundled (dptracker-eval-bundled): the accuracy gate (what it records, keeps and refuses),
the sets, the tables."""
import pytest

from dptracker_core.eval import bundled
from dptracker_core.tracker import paths


def _metrics(reference: float, reduced: float, path: str) -> dict:
    return {bundled.gate_folder("torch:fp32"): {"success": reference}, bundled.gate_folder(path): {"success": reduced}}


def test_gate_passes_within_one_point_on_every_set_and_keeps_other_paths():
    previous = {"paths": {"openvino:bf16": {"passed": False, "cpu": "another CPU", "sets": {}}}}
    sets = {"RealDay": _metrics(42.0, 41.2, "openvino:int8"),
            "Distractor": _metrics(60.0, 58.9, "openvino:int8")}
    deviations = {"openvino:int8": {"RealDay": 1.5, "Distractor": 2.5}}
    record = bundled.gate_record(["openvino:int8"], sets, deviations, previous)
    assert record["paths"]["openvino:bf16"] == previous["paths"]["openvino:bf16"]
    int8 = record["paths"]["openvino:int8"]
    assert not int8["passed"]                           # Distractor lost 1.1 points
    assert int8["sets"]["RealDay"]["delta"] == pytest.approx(-0.8)
    assert int8["sets"]["Distractor"]["mean_box_deviation_px"] == 2.5
    sets["Distractor"] = _metrics(60.0, 59.5, "openvino:int8")
    assert bundled.gate_record(["openvino:int8"], sets, deviations)["paths"]["openvino:int8"]["passed"]


def test_a_bf16_gate_is_refused_on_a_cpu_without_native_bf16(tmp_path, capsys, monkeypatch):
    monkeypatch.setattr(paths, "cpu_flags", lambda: {"avx512f", "avx512_vnni"})
    with pytest.raises(SystemExit) as exit_info:
        bundled.main(["--gate", "openvino:bf16", "--work", str(tmp_path)])
    assert exit_info.value.code == 2 and "native bf16" in capsys.readouterr().err
    assert not any(tmp_path.iterdir())


def test_source_held_out_validation_photographs_are_in_no_training_config(repo_root):
    import yaml

    packages = {pattern.split("/")[0] for pattern in bundled.VALIDATION_BACKGROUNDS}
    assert packages and not packages & {pattern.split("/")[0] for pattern in bundled.HELD_OUT_BACKGROUNDS}
    for config in (repo_root / "config").glob("train*.yaml"):
        for dataset in yaml.safe_load(config.read_text())["data"]["datasets"]:
            used = {pattern.split("/")[0] for pattern in dataset.get("options", {}).get("backgrounds", ())}
            assert not used & packages, f"{config.name} trains on validation photographs {used & packages}"
    assert set(bundled.VALIDATION_SETS) >= {"ValPhotoDay", "ValPhotoNight"}
    # The media these sets film are the ones training refuses.
    from dptracker_core.data.real_scenes import evaluation_only

    for pattern in (*bundled.VALIDATION_BACKGROUNDS, *bundled.HELD_OUT_BACKGROUNDS, *bundled.HELD_OUT_OBJECTS):
        assert evaluation_only(pattern), pattern


def test_validation_flights_use_seeds_and_cities_no_training_config_draws(repo_root):
    import yaml

    flights = set(bundled.FLIGHT_SEEDS)
    assert len(flights) == bundled.VALIDATION_SETS["ValFlight"]
    for config in (repo_root / "config").glob("train*.yaml"):
        for dataset in yaml.safe_load(config.read_text())["data"]["datasets"]:
            if dataset["name"] != "synthetic":
                continue
            options = dataset.get("options", {})
            first, count = options.get("seed", 0), options.get("num_sequences", 1000)
            worlds = options.get("num_worlds", 4)
            # Sequence k has seed first + k and the city first + k % worlds.
            trained = set(range(first, first + count)) | set(range(first, first + min(count, worlds)))
            assert not trained & flights, f"{config.name} trains on validation flights {sorted(trained & flights)[:3]}"


def test_help_says_where_the_outputs_go(capsys):
    with pytest.raises(SystemExit):
        bundled.main(["--help"])
    text = " ".join(capsys.readouterr().out.split())
    assert "where the sets, results, reports and summary.md go (default /tmp/dptracker_heldout)" in text
    assert "<checkpoint>.gate.json" in text


def test_unknown_set_name_is_refused_before_anything_is_written(tmp_path, capsys):
    with pytest.raises(SystemExit) as exit_info:
        bundled.main(["--validation", "--sets", "RealDay", "--work", str(tmp_path / "work")])
    assert exit_info.value.code == 2
    assert "no set RealDay" in capsys.readouterr().err and not (tmp_path / "work").exists()


def test_per_sequence_table_gives_the_paired_difference_and_its_standard_error():
    def tracker(values):
        return {"success": sum(values) / len(values), "precision": 0.0,
                "per_sequence": {f"s{k}": {"success": v} for k, v in enumerate(values)}}

    metrics = {"kept": tracker([40.0, 50.0, 60.0]), "new": tracker([42.0, 53.0, 61.0]), "CSRT": tracker([40.0, 50.0, 60.0])}
    mean, spread = bundled.paired_difference(metrics, "kept", "new")
    assert mean == pytest.approx(2.0) and spread == pytest.approx(1.0 / 3 ** 0.5)   # differences 2, 3, 1
    assert bundled.paired_difference(metrics, "kept", "CSRT") == (0.0, 0.0)
    assert bundled.per_sequence_table("ValDay", metrics).splitlines()[-1] == "| **minus kept, mean +- SE** | | +2.0 +- 0.6 | +0.0 +- 0.0 |"


def test_results_of_other_tracker_settings_go_to_their_own_folder():
    assert bundled.result_name("kept", ()) == "kept"
    assert bundled.result_name("kept", (("size_update_rate", 0.05), ("window_power", 2))) == \
        "kept@size_update_rate=0.05@window_power=2"
