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


def test_gone_sets_draw_seeds_no_other_set_nor_any_training_config_draws(repo_root):
    import yaml

    assert bundled.VALIDATION_SETS["ValGone"] == len(bundled.VAL_GONE_SEEDS) == 16
    assert bundled.HELD_OUT_SETS["Gone"] == len(bundled.GONE_SEEDS) == 16
    gone = set(bundled.VAL_GONE_SEEDS) | set(bundled.GONE_SEEDS)
    others = (bundled.REAL_SEEDS, bundled.DISTRACTOR_SEEDS, bundled.VALIDATION_SEEDS, bundled.DEFORM_SEEDS,
              bundled.PHOTO_SEEDS, bundled.FLIGHT_SEEDS)
    assert not gone & {seed for seeds in others for seed in seeds}
    for config in (repo_root / "config").glob("train*.yaml"):
        for dataset in yaml.safe_load(config.read_text())["data"]["datasets"]:
            if dataset["name"] == "real_scenes":
                first = dataset["options"].get("seed", 0)
                trained = range(first, first + dataset["options"]["num_sequences"])
                assert not any(seed in trained for seed in gone), f"{config.name} draws a Gone set's seeds"


def test_gone_sets_are_written_only_when_asked(tmp_path):
    for name, count in bundled.VALIDATION_SETS.items():   # every other set complete: nothing to write
        if name != "ValGone":
            (tmp_path / name / "anno").mkdir(parents=True)
            for k in range(count):
                (tmp_path / name / "anno" / f"{k}.txt").touch()
    roots = bundled.write_sets(tmp_path, tmp_path / "no_images", 10, validation=True)
    assert "ValGone" not in roots and not (tmp_path / "ValGone").exists()
    from dptracker_core.data.datasets import DatasetError

    with pytest.raises(DatasetError, match="no image root"):   # asked for, it is filmed
        bundled.write_sets(tmp_path, tmp_path / "no_images", 10, validation=True, requested=("ValGone",))


def test_the_summary_gives_the_confidence_auc_of_trackers_with_scores():
    metrics = {name: {"success": 50.0, "precision": 60.0, "per_sequence": {"s0": {"success": 50.0}}}
               for name in ("kept", "CSRT")}
    table = bundled.per_sequence_table("ValGone", metrics, {"score": {"kept": 0.6341, "CSRT": float("nan")},
                                                              "confidence": {"kept": 0.8124}})
    assert "| **score ROC AUC** | 0.634 | – |" in table.splitlines()
    assert "| **confidence ROC AUC** | 0.812 | – |" in table.splitlines()
