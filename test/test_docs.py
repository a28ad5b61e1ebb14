"""The documentation matches the code and the tree: the node's parameter table, every relative link and
image, the README's and the model card's length, pages free of machine paths and of how they were made,
every figure in one place (a generated table's figures and the key figures restated elsewhere only
beside a link to their page), the model card's gate table against the gate file, and the benchmark
page tool."""
import importlib.util
import json
import re
from decimal import ROUND_HALF_EVEN, ROUND_HALF_UP, Decimal
from pathlib import Path

import pytest
import yaml

REPO = Path(__file__).resolve().parent.parent
README = REPO / "README.md"
MODEL_CARD = REPO / "docs" / "model-card.md"
# The docs pages, and the other READMEs that describe a part of the tree.
PAGES = [README, *sorted((REPO / "docs").rglob("*.md")), REPO / "tools" / "device" / "README.md"]
README_MAX_LINES = 220
MODEL_CARD_MAX_LINES = 250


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


FORBIDDEN = [r"/root\b", r"/work\b", r"/home/", r"/tmp/", r"\bsessions?\b", r"\bthis task\b",
             r"\blent\b", r"\bissue #"]


@pytest.mark.parametrize("page", PAGES, ids=lambda p: str(p.relative_to(REPO)))
def test_pages_name_no_machine_paths_and_not_how_they_were_made(page):
    text = page.read_text()
    found = [m.group(0) for pattern in FORBIDDEN for m in re.finditer(pattern, text, flags=re.IGNORECASE)]
    assert not found, f"{page.relative_to(REPO)}: {found}"


def test_the_model_card_describes_the_shipped_file():
    text = MODEL_CARD.read_text()
    assert len(text.splitlines()) <= MODEL_CARD_MAX_LINES
    # Dates and commits belong to the experiments page, which keeps the history.
    history = re.findall(r"\b20\d\d-\d\d-\d\d\b|`[0-9a-f]{7,40}`", without_code_blocks(text))
    assert not history, f"docs/model-card.md names dates or commits (they go to docs/experiments.md): {history}"


# Every figure in one place ---------------------------------------------------------------------------

# A tool writes its part of a page between "<!-- TOOL: begin -->" and "<!-- TOOL: end -->"
# (tools/bench_page.py: the benchmark tables).
GENERATED = re.compile(r"<!-- (?P<tool>[\w.-]+): begin -->(?P<body>.*?)<!-- (?P=tool): end -->", re.DOTALL)
# A figure with its unit in prose: "59.3 ms", "22.1 %", "66.0-76.3 ms", "59.29 / 110.01 ms".
NUMBER = r"\d+(?:\.\d+)?"
FIGURE = re.compile(rf"(?<![\w.]){NUMBER}(?:\s?(?:-|/|to)\s?{NUMBER})*\s?(?P<unit>ms|%|MB|FPS|px)(?![\w])")
GATE_FILE = REPO / "dptracker_core" / "assets" / "dptracker_t_bundled.gate.json"


def rounded(value: float, decimals: int) -> str:
    """``value`` as a page writes it: rounded half up from its decimal digits (80.35 is 80.4)."""
    return str(Decimal(repr(value)).quantize(Decimal(1).scaleb(-decimals), ROUND_HALF_UP))


def gate_deltas(entry: dict) -> str:
    """A gate file entry's AUC differences from fp32 as the model card writes them: -0.45 / +2.47 / +3.34."""
    return " / ".join(("+" if s["delta"] > 0 else "") + rounded(s["delta"], 2) for s in entry["sets"].values())


# Kinds of figure that have one home: a page states one only on its home page or beside a link to it.
KEY_FIGURES = [
    ("the node's first box after launch", re.compile(rf"\bfirst box\b[^.]*?\b{NUMBER} ?s\b"), "docs/benchmarks"),
    ("the share of frames the node boxed",
     re.compile(rf"\b(?:tracked|boxed)\s+{NUMBER}(?:-{NUMBER})? ?%|\b\d+ ?(?:of|/) ?\d+ frames (?:boxed|with a box)"),
     "docs/benchmarks"),
    ("a latency p95", re.compile(rf"\bp95\b[^.]*?\b{NUMBER} ?ms\b"), "docs/benchmarks"),
    *[("the bundled model's accuracy gate", re.compile(re.escape(gate_deltas(entry))), "docs/model-card.md")
      for entry in json.loads(GATE_FILE.read_text())["paths"].values()],
]


def column_unit(title: str) -> str | None:
    """The unit a generated table's column is in, as prose writes it after a number."""
    title = title.lower()
    for suffix, unit in ((" ms", "ms"), ("%", "%"), ("percent", "%"), (" mb", "MB"), ("fps", "FPS"), (" px", "px")):
        if title.endswith(suffix):
            return unit
    return None


def generated_figures(page: Path) -> list[tuple[str, str, str]]:
    """(unit, cell, where) of every number in the tables a tool wrote on ``page``."""
    figures = []
    for block in GENERATED.finditer(page.read_text()):
        rows = [line for line in block["body"].splitlines() if line.startswith("|")]
        if not rows:
            continue
        header = [cell.strip() for cell in rows[0].strip().strip("|").split("|")]
        for row in rows[2:]:
            cells = [cell.strip() for cell in row.strip().strip("|").split("|")]
            for title, cell in zip(header, cells, strict=False):
                unit = column_unit(title)
                if unit and re.fullmatch(r"\d+\.\d+", cell):
                    figures.append((unit, cell, f"{cells[0]} {title}"))
    return figures


def rounds_to(cell: str, written: str) -> bool:
    """Whether ``written`` is ``cell`` rounded to the decimals it shows (at least one: an integer
    such as "60 %" says too little to be told from another measurement)."""
    decimals = len(written.partition(".")[2])
    if not decimals or decimals > len(cell.partition(".")[2]):
        return False
    step = Decimal(1).scaleb(-decimals)
    return Decimal(written) in {Decimal(cell).quantize(step, rounding) for rounding in (ROUND_HALF_UP, ROUND_HALF_EVEN)}


def statements(page: Path) -> list[str]:
    """The page's prose in sentences, each table row and list item on its own (code blocks left out)."""
    units = []
    for block in re.split(r"\n\s*\n", without_code_blocks(page.read_text())):
        lines = block.strip().splitlines()
        if not lines:
            continue
        if lines[0].startswith("|"):
            units += lines
            continue
        items, item = [], []
        for line in lines:
            if re.match(r"\s*[-*] ", line) and item:
                items.append(" ".join(item))
                item = []
            item.append(line.strip())
        items.append(" ".join(item))
        for text in items:
            units += re.split(r"(?<=[.!?])\s+(?=[A-Z(\[`*])", text)
    return units


def links_to(page: Path, text: str, home: Path) -> bool:
    """Whether ``text`` (on ``page``) links to ``home``, a page or a folder of pages."""
    for link in re.findall(r"\]\(([^)\s]+)\)", text):
        if re.match(r"[a-z]+:", link):
            continue
        target = (page.parent / link.partition("#")[0]).resolve() if link.partition("#")[0] else page.resolve()
        if target == home or target.is_relative_to(home):
            return True
    return False


def restated_figures(page: Path, source: Path) -> list[str]:
    """The figures of ``source``'s generated tables that ``page`` states in a sentence (or table row)
    without a link to ``source``."""
    figures = generated_figures(source)
    restated = []
    for sentence in statements(page) if figures else []:
        if links_to(page, sentence, source.resolve()):
            continue
        for match in FIGURE.finditer(sentence):
            restated += [f"{written} {unit} ({where})" for written in re.findall(NUMBER, match.group(0))
                         for unit, cell, where in figures if unit == match["unit"] and rounds_to(cell, written)]
    return restated


@pytest.mark.parametrize("page", PAGES, ids=lambda p: str(p.relative_to(REPO)))
def test_figures_of_a_generated_table_are_restated_only_beside_a_link_to_it(page):
    restated = {str(source.relative_to(REPO)): found for source in PAGES if source != page
                for found in [restated_figures(page, source)] if found}
    assert not restated, f"{page.relative_to(REPO)} restates generated figures without a link to them: {restated}"


def test_the_figure_check_finds_a_restated_figure_and_nothing_else(tmp_path):
    generated = tmp_path / "bench.md"
    generated.write_text("# Bench\n\n<!-- bench_page.py: begin -->\n\n| tracker | median ms | AUC % |\n"
                         "|---|---:|---:|\n| `t:auto:auto` | 59.29 | 22.1 |\n\n<!-- bench_page.py: end -->\n")
    assert [(unit, cell) for unit, cell, _ in generated_figures(generated)] == [("ms", "59.29"), ("%", "22.1")]
    other = tmp_path / "other.md"
    other.write_text("The default path takes 59.3 ms a frame. On [the page](bench.md#bench) it takes 59.3 ms.\n\n"
                     "- Two threads: 22 % of the rate, 59 ms, 59.30 ms, 22.1 px.\n- AUC 22.1 % (e.g. one run).\n\n"
                     "```\n59.29 ms\n```\n")
    assert restated_figures(other, generated) == ["59.3 ms (`t:auto:auto` median ms)", "22.1 % (`t:auto:auto` AUC %)"]


@pytest.mark.parametrize("page", PAGES, ids=lambda p: str(p.relative_to(REPO)))
def test_key_figures_are_stated_on_their_page_or_beside_a_link_to_it(page):
    stray = []
    for kind, pattern, home in KEY_FIGURES:
        home_path = (REPO / home).resolve()
        if page.resolve() == home_path or page.resolve().is_relative_to(home_path):
            continue
        stray += [f"{kind}: {sentence.strip()[:120]!r}" for sentence in statements(page)
                  if pattern.search(sentence) and not links_to(page, sentence, home_path)]
    assert not stray, f"{page.relative_to(REPO)} states figures that live elsewhere without a link: {stray}"


def test_the_model_card_gate_table_is_the_gate_file():
    gate = json.loads(GATE_FILE.read_text())
    text = MODEL_CARD.read_text()
    rows = table_after(text, "| path | CPU |")
    assert gate["paths"], "the gate file records no path"
    for name, entry in gate["paths"].items():
        backend, precision = name.split(":")
        row = next((r for r in rows if f"`--gate {name}`" in r[0]), None)
        assert row, f"the model card's gate table has no row for {name}"
        sets = entry["sets"]
        assert list(sets) == ["RealDay", "RealNight", "Distractor"]
        assert row[2] == gate_deltas(entry), (name, row[2])
        deviation = " / ".join(rounded(s["mean_box_deviation_px"], 1) for s in sets.values()) + " px"
        assert row[3] == deviation, (name, row[3])
        assert ("**passed**" if entry["passed"] else "**failed**") in row[4], (name, row[4])
        assert backend.lower() in row[0].lower() and precision in row[0]
        fp32 = " / ".join(rounded(s["auc_fp32"], 1) for s in sets.values())
        assert f"torch fp32 scored {fp32}" in " ".join(text.split()), f"the gate run's fp32 AUC {fp32}"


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
