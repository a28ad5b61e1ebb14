"""The documentation matches the code and the tree: the node's parameter table, every relative link and
image, the README's length, pages free of machine paths and of how they were made, and the benchmark
page tool."""
import importlib.util
import json
import re
from pathlib import Path

import pytest
import yaml

REPO = Path(__file__).resolve().parent.parent
README = REPO / "README.md"
PAGES = [README, *sorted((REPO / "docs").rglob("*.md"))]
README_MAX_LINES = 220


def without_code_blocks(text: str) -> str:
    return re.sub(r"^```.*?^```", "", text, flags=re.DOTALL | re.MULTILINE)


def table_after(text: str, header: str) -> list[list[str]]:
    """The cells of the markdown table whose header row starts with ``header``."""
    lines = text.split("\n" + header, 1)[1].split("\n\n", 1)[0].splitlines()[2:]
    return [[cell.strip() for cell in line.strip().strip("|").split("|")] for line in lines]


def test_node_parameter_table_lists_every_parameter_with_its_default():
    from dptracker_ros.parameters import PARAMETERS

    rows = table_after((REPO / "docs" / "node.md").read_text(), "| name | default | set |")
    names = [re.fullmatch(r"`([a-z_]+)`", row[0]).group(1) for row in rows]
    assert names == [spec.name for spec in PARAMETERS]
    for row, spec in zip(rows, PARAMETERS, strict=True):
        default = yaml.safe_load(re.fullmatch(r"`(.*)`", row[1]).group(1))
        assert default == spec.default and type(default) is type(spec.default), (spec.name, row[1])
        assert row[2] == ("read-only" if spec.read_only else "runtime"), spec.name


def slug(heading: str) -> str:
    """GitHub's anchor of a heading."""
    text = re.sub(r"[`*]|\[([^\]]*)\]\([^)]*\)", r"\1", heading.strip().lower())
    return re.sub(r"[^\w\- ]", "", text).replace(" ", "-")


def anchors(page: Path) -> set[str]:
    return {slug(line.lstrip("#")) for line in without_code_blocks(page.read_text()).splitlines()
            if line.startswith("#")}


def links(page: Path) -> list[str]:
    text = without_code_blocks(page.read_text())
    return re.findall(r"\]\(([^)\s]+)(?:\s+\"[^\"]*\")?\)", text) + re.findall(r"<img[^>]+src=\"([^\"]+)\"", text)


@pytest.mark.parametrize("page", PAGES, ids=lambda p: str(p.relative_to(REPO)))
def test_relative_links_and_images_point_to_what_exists(page):
    broken = []
    for link in links(page):
        if re.match(r"[a-z]+:", link):      # https:, mailto:
            continue
        target, _, anchor = link.partition("#")
        path = (page.parent / target).resolve() if target else page
        if not path.exists():
            broken.append(link)
        elif anchor and path.suffix == ".md" and anchor not in anchors(path):
            broken.append(f"{link} (no such heading)")
    assert not broken, f"{page.relative_to(REPO)}: {broken}"


def test_every_docs_page_is_reachable_from_the_readme():
    seen, todo = set(), [README.resolve()]
    while todo:
        page = todo.pop()
        if page in seen:
            continue
        seen.add(page)
        for link in links(page):
            target = (page.parent / link.partition("#")[0]).resolve()
            if target.suffix == ".md" and target.is_file() and target.is_relative_to(REPO):
                todo.append(target)
    assert not {p.resolve() for p in PAGES} - seen


def test_readme_is_a_front_page():
    assert len(README.read_text().splitlines()) <= README_MAX_LINES


FORBIDDEN = [r"/root\b", r"/work\b", r"/home/", r"/tmp/dptracker", r"\bsessions?\b", r"\bthis task\b",
             r"\blent\b", r"\bissue #"]


@pytest.mark.parametrize("page", PAGES, ids=lambda p: str(p.relative_to(REPO)))
def test_pages_name_no_machine_paths_and_not_how_they_were_made(page):
    text = page.read_text()
    found = [m.group(0) for pattern in FORBIDDEN for m in re.finditer(pattern, text, flags=re.IGNORECASE)]
    assert not found, f"{page.relative_to(REPO)}: {found}"


# tools/bench_page.py -----------------------------------------------------------------------------

def bench_page():
    spec = importlib.util.spec_from_file_location("bench_page", REPO / "tools" / "bench_page.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


ROWS = [{"name": "t:auto:auto", "median_ms": 54.21, "p95_ms": 63.1, "fps": 18.4, "peak_rss_mb": 483.2,
         "success_auc": 71.8, "precision_20px": 98.7, "max_box_deviation_px": None, "forward_max_error": None,
         "x_csrt": 0.39, "path": "openvino fp32", "gflops": 12.5, "roofline_percent": 3.25},
        {"name": "opencv:csrt", "median_ms": 21.2, "p95_ms": 26.0, "fps": 47.2, "peak_rss_mb": 150.0,
         "success_auc": 60.1, "precision_20px": 80.2, "max_box_deviation_px": None, "forward_max_error": None,
         "x_csrt": 1.0, "path": "", "gflops": None, "roofline_percent": None}]


def test_bench_page_writes_command_cpu_and_table(tmp_path):
    results = tmp_path / "bench.json"
    results.write_text(json.dumps(ROWS))
    out = tmp_path / "docs" / "benchmarks" / "xeon-amx.md"
    assert bench_page().main([str(results), "--cpu-kind", "xeon-amx", "--out", str(out), "--command",
                              "dptracker-bench --frames 120", "--cpu", "Intel(R) Xeon(R) Processor, AMX yes"]) == 0
    text = out.read_text()
    assert text.startswith("# Benchmarks: xeon-amx\n")
    assert "dptracker-bench --frames 120" in text and "**CPU: Intel(R) Xeon(R) Processor, AMX yes**" in text
    rows = table_after(text, "| tracker |")
    header = text.split("\n| tracker |", 1)[1].splitlines()[0]
    assert [c.strip() for c in header.strip("|").split("|")] == [
        "path", "median ms", "p95 ms", "FPS", "RSS MB", "AUC %", "P@20 %", "x CSRT", "gflops", "roofline percent"]
    assert rows[0] == ["`t:auto:auto`", "openvino fp32", "54.21", "63.10", "18.4", "483", "71.8", "98.7", "0.39",
                       "12.5", "3.25"]
    assert rows[1][:3] == ["`opencv:csrt`", "", "21.20"] and rows[1][-2:] == ["", ""]


def test_bench_page_replaces_only_its_own_part(tmp_path):
    results = tmp_path / "bench.json"
    results.write_text(json.dumps({"cpu": "AMD EPYC, AMX no", "command": "dptracker-bench", "results": ROWS[1:]}))
    out = tmp_path / "page.md"
    out.write_text("# Notes\n\nWritten by hand.\n")
    tool = bench_page()
    for _ in range(2):
        assert tool.main([str(results), "--cpu-kind", "epyc", "--out", str(out)]) == 0
    text = out.read_text()
    assert text.startswith("# Notes\n\nWritten by hand.\n") and text.count(tool.BEGIN) == 1
    assert "**CPU: AMD EPYC, AMX no**" in text and "gflops" not in text


def test_bench_page_wants_the_cpu_named(tmp_path):
    results = tmp_path / "bench.json"
    results.write_text(json.dumps(ROWS))
    with pytest.raises(SystemExit):
        bench_page().main([str(results), "--cpu-kind", "xeon-amx", "--out", str(tmp_path / "p.md"),
                           "--command", "dptracker-bench"])
