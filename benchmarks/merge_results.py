"""Rebuild the sections of benchmarks/RESULTS.md from the per-part files the benchmark scripts rewrite.

``python benchmarks/merge_results.py``: every ``## `` section of RESULTS.md whose heading matches the first
heading of a ``RESULTS_<part>.md`` file is replaced by that file's content (headings demoted to ``##``);
sections with no part file (the summary, long runs, shared CPU) are kept as they are, in their order; part
files not yet in RESULTS.md are appended.
"""

from __future__ import annotations

import re
from pathlib import Path

HERE = Path(__file__).resolve().parent
PARTS = ["spectrum", "sim", "realism", "datasets", "baselines", "backend", "model", "refine", "eval", "reliability"]


def _demote(text: str) -> tuple[str, str]:
    """``(heading title, text)`` with the first heading made a ``##`` and the rest nested below it."""
    lines = text.strip("\n").splitlines()
    level = len(re.match(r"#+", lines[0]).group(0))
    shift = level - 2
    out = ["## " + lines[0][level + 1:]]
    for ln in lines[1:]:
        m = re.match(r"(#+) ", ln)
        if m:  # every later heading nests below the part's own (a part file may hold several top headings)
            ln = "#" * max(3, len(m.group(1)) - shift) + ln[len(m.group(1)):]
        out.append(ln)
    return out[0][3:].strip(), "\n".join(out) + "\n"


def _key(title: str) -> str:
    return re.sub(r"\W+", " ", title).strip().lower()[:40]


def merge(results: Path = HERE / "RESULTS.md") -> str:
    text = results.read_text()
    head, *sections = re.split(r"(?m)^(?=## )", text)
    parts = {}
    for name in PARTS:
        p = HERE / f"RESULTS_{name}.md"
        if p.is_file():
            title, body = _demote(p.read_text())
            parts[_key(title)] = body
    used, out = set(), [head]
    for sec in sections:
        k = _key(sec.splitlines()[0][3:])
        if k in parts:
            out.append(parts[k] + "\n")
            used.add(k)
        else:
            out.append(sec)
    out += [parts[k] + "\n" for k in parts if k not in used]
    return "".join(out)


if __name__ == "__main__":
    merged = merge()
    (HERE / "RESULTS.md").write_text(merged)
    print(f"RESULTS.md rebuilt ({merged.count(chr(10))} lines)")
