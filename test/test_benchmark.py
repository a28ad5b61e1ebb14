"""dptracker-bench: the roofline columns and the JSON that the benchmark pages are written from."""
import json

import pytest

from dptracker_core.benchmark import MATMUL_ROUNDS_PER_BURST, MATMUL_SHAPES, MatmulProbe, main, matmul_gflops

pytestmark = pytest.mark.slow   # two short tracker runs in child processes


def test_bench_json_has_the_cpu_the_matmul_rate_and_each_paths_share_of_it(tmp_path, capsys):
    out = tmp_path / "bench.json"
    assert main(["--frames", "11", "--configs", "t:torch:fp32", "opencv:kcf", "--threads", "1", "--json", str(out)]) == 0
    record = json.loads(out.read_text())
    assert "AVX512-VNNI" in record["cpu"] and "AMX" in record["cpu"]
    assert record["command"].startswith("dptracker-bench --frames 11")
    rate = record["matmul_gflops_one_thread"]
    assert record["matmul_gflops_by_threads"] == {"1": rate}
    t, kcf = record["results"]
    assert (t["name"], t["threads"], kcf["name"]) == ("t:torch:fp32", 1, "opencv:kcf")
    # T runs about 2.4 G multiply-accumulates per search: GFLOP/s x seconds per frame gives that back.
    assert 3.0 < t["gflops"] * t["median_ms"] / 1000 < 7.0
    # The limit T is held against was sampled in T's own run (two bursts in 10 frames), not the parent's.
    assert t["matmul_gflops"] > 1.0 and t["matmul_gflops"] != rate
    assert t["roofline_percent"] == pytest.approx(100 * t["gflops"] / t["matmul_gflops"])
    assert kcf["gflops"] is None and kcf["matmul_gflops"] is None and kcf["roofline_percent"] is None
    assert "GFLOP/s" in capsys.readouterr().out


def test_matmul_rate_is_a_rate_of_the_block_shapes():
    assert {k for _, k, _ in MATMUL_SHAPES} == {192, 768}
    assert matmul_gflops(1, 0.2) > 1.0


def test_matmul_probe_keeps_every_round_of_its_bursts_and_reports_their_median():
    probe = MatmulProbe(1)
    assert probe.rates == []      # the warm-up burst is not kept
    probe.burst()
    probe.burst()
    assert len(probe.rates) == 2 * MATMUL_ROUNDS_PER_BURST
    ordered = sorted(probe.rates)
    assert probe.gflops == pytest.approx((ordered[4] + ordered[5]) / 2)
