#!/usr/bin/env python
"""Turn the JSON of ``dptracker-bench --json FILE`` into a benchmark page ``docs/benchmarks/<cpu-kind>.md``.

    .venv/bin/python tools/bench_page.py bench.json --cpu-kind xeon-amx --command "dptracker-bench ..." \
        [--cpu "Intel(R) Xeon(R) Processor, AMX yes, AVX512-BF16 yes"] [--out PAGE] [--title TITLE]

The JSON is the list dptracker-bench writes (one object per tracker), or an object with that list as
"results" and optional "cpu" and "command". The page gets the command, the CPU line and one row per
tracker: dptracker-bench's own fields under its column names, then every other numeric field as a
column of its own. On an existing page only the part between this tool's markers is replaced (or it
is appended), so notes written around it stay.
"""
from __future__ import annotations

import argparse
import json
import re
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
# Field, column name, format: the columns of dptracker-bench's printed table, in its order.
KNOWN = (("name", "tracker", "`"), ("path", "path", ""), ("median_ms", "median ms", ".2f"),
         ("p95_ms", "p95 ms", ".2f"), ("fps", "FPS", ".1f"), ("peak_rss_mb", "RSS MB", ".0f"),
         ("success_auc", "AUC %", ".1f"), ("precision_20px", "P@20 %", ".1f"), ("x_csrt", "x CSRT", ".2f"),
         ("max_box_deviation_px", "box dev px", ".3f"), ("forward_max_error", "fwd err", ".2e"))
META = ("cpu", "command")
BEGIN, END = "<!-- bench_page.py: begin -->", "<!-- bench_page.py: end -->"


def is_number(value) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def load(path: Path) -> tuple[list[dict], dict]:
    """The rows and the run's own fields (cpu, command) of a dptracker-bench JSON file."""
    data = json.loads(path.read_text())
    rows = data.get("results", []) if isinstance(data, dict) else data
    if not isinstance(rows, list) or not rows or not all(isinstance(r, dict) and "name" in r for r in rows):
        raise ValueError(f"{path}: no dptracker-bench results (a list of objects with a 'name')")
    meta = {key: data[key] for key in META if isinstance(data, dict) and isinstance(data.get(key), str)}
    cpus = {row.get("cpu") for row in rows}
    if "cpu" not in meta and len(cpus) == 1 and isinstance(next(iter(cpus)), str):
        meta["cpu"] = cpus.pop()
    return rows, meta


def columns(rows: list[dict]) -> list[tuple[str, str, str]]:
    present = [c for c in KNOWN if any(row.get(c[0]) not in (None, "") for row in rows)]
    known = {c[0] for c in KNOWN} | set(META)
    extra = []
    for row in rows:
        for key, value in row.items():
            if key not in known and key not in extra and is_number(value) and \
                    all(is_number(r.get(key)) or r.get(key) is None for r in rows):
                extra.append(key)
    return present + [(key, key.replace("_", " "), None) for key in extra]


def cell(value, fmt: str | None) -> str:
    if value is None:
        return ""
    if not is_number(value):
        text = str(value).replace("|", "\\|")
        return f"`{text}`" if fmt == "`" else text
    if fmt:
        return format(value, fmt)
    return str(value) if isinstance(value, int) else format(value, ".0f" if abs(value) >= 1000 else ".3g")


def table(rows: list[dict]) -> str:
    cols = columns(rows)
    numeric = [any(is_number(row.get(key)) for row in rows) for key, _, _ in cols]
    lines = ["| " + " | ".join(title for _, title, _ in cols) + " |",
             "|" + "|".join("---:" if n else "---" for n in numeric) + "|"]
    lines += ["| " + " | ".join(cell(row.get(key), fmt) for key, _, fmt in cols) + " |" for row in rows]
    return "\n".join(lines)


def section(rows: list[dict], command: str, cpu: str) -> str:
    return "\n".join([BEGIN, "", f"**CPU: {cpu}**", "", "```bash", command, "```", "", table(rows), "", END])


def write_page(out: Path, generated: str, title: str) -> None:
    if out.is_file():
        text = out.read_text()
        if BEGIN in text and END in text:
            head, rest = text.split(BEGIN, 1)
            text = head + generated + rest.split(END, 1)[1]
        else:
            text = text.rstrip("\n") + "\n\n" + generated + "\n"
    else:
        text = f"# {title}\n\n{generated}\n"
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(text)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("json", type=Path, help="the file dptracker-bench --json wrote")
    parser.add_argument("--cpu-kind", required=True, help="page name, e.g. xeon-amx")
    parser.add_argument("--command", help="the dptracker-bench command line (default: the JSON's 'command')")
    parser.add_argument("--cpu", help="lscpu model and AMX / AVX512-BF16 / VNNI flags (default: the JSON's 'cpu')")
    parser.add_argument("--out", type=Path, help="default: docs/benchmarks/<cpu-kind>.md")
    parser.add_argument("--title", help="heading of a new page (default: Benchmarks: <cpu-kind>)")
    args = parser.parse_args(argv)
    if not re.fullmatch(r"[a-z0-9][a-z0-9-]*", args.cpu_kind):
        parser.error(f"--cpu-kind {args.cpu_kind!r}: lower-case letters, digits and '-' only")
    try:
        rows, meta = load(args.json)
    except (OSError, ValueError) as error:
        parser.error(str(error))
    command, cpu = args.command or meta.get("command"), args.cpu or meta.get("cpu")
    if not command or not cpu:
        parser.error("name the " + " and the ".join(n for n, v in (("command (--command)", command),
                                                                     ("CPU (--cpu)", cpu)) if not v)
                     + " (the JSON does not hold it)")
    out = args.out or REPO / "docs" / "benchmarks" / f"{args.cpu_kind}.md"
    write_page(out, section(rows, command, cpu), args.title or f"Benchmarks: {args.cpu_kind}")
    print(out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
