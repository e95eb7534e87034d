"""A sweep's outputs: ``results.csv``, ``results.json``, ``junit.xml``, ``summary.md`` and the
summary grids' heat maps (``summary_*.png``, matplotlib; skipped with a note without it).

The summary grids are laid out as Euro NCAP lays out its AEB grids: one parameter down the
rows (e.g. the host's speed), another across the columns (e.g. the lead's deceleration or the
overlap), one grid per combination of the other parameters, each cell the case's status (or
a KPI's value), coloured.
"""

from __future__ import annotations

import csv
import json
import math
import xml.etree.ElementTree as ET
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from hil_tests.sweep import STATUSES, Case, Sweep

STATUS_MARK = {
    "passed": "pass", "known_failure": "known", "failed": "FAIL", "error": "ERROR",
    "timeout": "TIMEOUT", None: "-",
}  # fmt: skip
STATUS_COLOUR = {
    "passed": "#2e7d32", "known_failure": "#f9a825", "failed": "#c62828", "error": "#616161",
    "timeout": "#424242", None: "#ffffff",
}  # fmt: skip


def _value_text(v: Any) -> str:
    if v is None:
        return ""
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, float):
        return f"{v:.4g}"
    if isinstance(v, str):
        return v
    return json.dumps(v, sort_keys=True)


def _limit_text(limit: Any) -> str:
    """A check's limit as the report shows it: ``>= 2``, ``<= 2.5``, ``1..3``."""
    if isinstance(limit, dict) and set(limit) <= {"min", "max"} and limit:
        lo, hi = limit.get("min"), limit.get("max")
        if lo is not None and hi is not None:
            return f"{_value_text(lo)}..{_value_text(hi)}"
        return f">= {_value_text(lo)}" if lo is not None else f"<= {_value_text(hi)}"
    return _value_text(limit)


def _param_text(v: Any) -> str:
    if isinstance(v, str) and v.endswith((".yaml", ".yml")):
        return Path(v).stem
    return _value_text(v)


def failed_text(res: dict[str, Any]) -> str:
    """``name (value; limit)`` of each failed check, ``; ``-separated (known failures
    marked ``[known #ISSUE]``)."""
    parts = []
    for c in res.get("failed_checks", []):
        k = c.get("known_failure")
        mark = f" [known #{k['issue']}]" if k else ""
        parts.append(f"{c['name']} {_value_text(c.get('value'))} (limit "
                     f"{_limit_text(c.get('limit'))}){mark}")  # fmt: skip
    return "; ".join(parts)


def counts(results: Sequence[dict[str, Any]]) -> dict[str, int]:
    out = dict.fromkeys(STATUSES, 0)
    for r in results:
        out[r["status"]] += 1
    return out


def write_csv(sweep: Sweep, results: Sequence[dict[str, Any]], path: Path) -> None:
    names = sweep.spec.parameters.all_names
    kpi_names = sorted({k for r in results for k in r.get("kpis", {})},
                       key=lambda k: (k != "collision", k))  # fmt: skip
    with path.open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["case_id", "index", "status", *names, "wall_s", "failed_checks", "failure",
                    *kpi_names])  # fmt: skip
        for r in results:
            w.writerow(
                [r["case_id"], r["index"], r["status"],
                 *(_param_text(r["params"].get(n)) for n in names), r.get("wall_s"),
                 failed_text(r), r.get("failure") or "",
                 *(_value_text(r.get("kpis", {}).get(k)) for k in kpi_names)]
            )  # fmt: skip


def write_json(sweep: Sweep, results: Sequence[dict[str, Any]], path: Path, meta: dict) -> None:
    doc = {
        "sweep": sweep.name, "sweep_file": str(sweep.path), "description": sweep.spec.description,
        "parameters": sweep.spec.parameters.all_names, "counts": counts(results), **meta,
        "cases": list(results),
    }  # fmt: skip
    path.write_text(json.dumps(doc, indent=2, default=str) + "\n")


def write_junit(sweep: Sweep, results: Sequence[dict[str, Any]], path: Path) -> None:
    """One testcase per case: ``failure`` with the failed checks (a failed case), ``skipped``
    for a case whose failures are all declared known failures (as pytest reports an xfail),
    ``error`` with the tail of the case's process outputs (a crash or a timeout)."""
    c = counts(results)
    suite = ET.Element(
        "testsuite", name=f"sweep.{sweep.name}", tests=str(len(results)),
        failures=str(c["failed"]), errors=str(c["error"] + c["timeout"]),
        skipped=str(c["known_failure"]),
        time=f"{sum(float(r.get('wall_s') or 0) for r in results):.3f}",
    )  # fmt: skip
    for r in results:
        wall = f"{float(r.get('wall_s') or 0):.3f}"
        tc = ET.SubElement(
            suite, "testcase", classname=f"sweep.{sweep.name}", name=r["case_id"], time=wall
        )
        props = ET.SubElement(tc, "properties")
        for k, v in r["params"].items():
            ET.SubElement(props, "property", name=k, value=_param_text(v))
        st = r["status"]
        if st == "failed":
            el = ET.SubElement(tc, "failure", type="failed_checks", message=failed_text(r))
            el.text = "\n".join(
                f"{x['name']}: {_value_text(x.get('value'))} (limit {_limit_text(x.get('limit'))})"
                for x in r.get("failed_checks", [])
            )
        elif st == "known_failure":
            ET.SubElement(tc, "skipped", type="known_failure",
                          message="known failures only: " + failed_text(r))  # fmt: skip
        elif st in ("error", "timeout"):
            el = ET.SubElement(tc, "error", type=st, message=str(r.get("failure") or st))
            el.text = "\n".join(
                f"--- {name} (last lines)\n{text}" for name, text in
                (r.get("output_tail") or {}).items()
            )  # fmt: skip
    ET.indent(suite)
    ET.ElementTree(suite).write(path, encoding="utf-8", xml_declaration=True)


def cell_value(res: dict[str, Any] | None, value: str) -> Any:
    if res is None:
        return None
    if value == "status":
        return res["status"]
    return res.get("kpis", {}).get(value)


def grids(sweep: Sweep, results: Sequence[dict[str, Any]]) -> list[dict[str, Any]]:
    """The summary's grids: for each combination of the parameters other than the rows and
    the columns, ``{"fixed": {...}, "rows": [...], "columns": [...], "cells": [[res|None]]}``
    (row and column values in the order the sweep file gives them)."""
    spec = sweep.spec.summary
    if spec is None:
        return []
    names = sweep.spec.parameters.all_names
    others = [n for n in names if n not in (spec.rows, spec.columns)]

    def key(v: Any) -> str:
        return json.dumps(v, sort_keys=True, default=str)

    def ordered(name: str, subset) -> list[Any]:
        seen: dict[str, Any] = {}
        for r in subset:
            seen.setdefault(key(r["params"][name]), r["params"][name])
        return list(seen.values())

    groups: dict[str, list[dict]] = {}
    for r in sorted(results, key=lambda r: r["index"]):
        groups.setdefault(key({n: r["params"][n] for n in others}), []).append(r)
    out = []
    for members in groups.values():
        rows, cols = ordered(spec.rows, members), ordered(spec.columns, members)
        cells: list[list[dict | None]] = [[None] * len(cols) for _ in rows]
        ri = {key(v): i for i, v in enumerate(rows)}
        ci = {key(v): i for i, v in enumerate(cols)}
        for r in members:
            cells[ri[key(r["params"][spec.rows])]][ci[key(r["params"][spec.columns])]] = r
        fixed = {n: members[0]["params"][n] for n in others}
        out.append({"fixed": fixed, "rows": rows, "columns": cols, "cells": cells})
    return out


def grid_markdown(sweep: Sweep, g: dict[str, Any]) -> str:
    spec = sweep.spec.summary
    assert spec is not None
    head = f"| {spec.rows} \\ {spec.columns} | " + " | ".join(map(_param_text, g["columns"]))
    lines = [head + " |", "|---" * (len(g["columns"]) + 1) + "|"]
    for rv, row in zip(g["rows"], g["cells"], strict=True):
        cells = []
        for res in row:
            v = cell_value(res, spec.value)
            if spec.value == "status":
                cells.append(STATUS_MARK[v])
            else:
                mark = (
                    ""
                    if res is None or res["status"] == "passed"
                    else f" ({STATUS_MARK[res['status']]})"
                )
                cells.append(_value_text(v) + mark if res is not None else "-")
        lines.append(f"| **{_param_text(rv)}** | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def _fixed_label(fixed: dict[str, Any]) -> str:
    return ", ".join(f"{k} = {_param_text(v)}" for k, v in fixed.items())


def write_heatmaps(sweep: Sweep, gs: list[dict[str, Any]], out_dir: Path) -> list[Path] | str:
    """One PNG per grid; a note (str) instead when matplotlib is missing."""
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
        from matplotlib.colors import ListedColormap
    except ImportError as exc:
        return f"heat maps skipped ({exc}); install matplotlib"
    spec = sweep.spec.summary
    assert spec is not None
    paths = []
    for i, g in enumerate(gs):
        nr, nc = len(g["rows"]), len(g["columns"])
        fig, ax = plt.subplots(figsize=(1.2 + 1.1 * nc, 1.0 + 0.6 * nr), dpi=110)
        if spec.value == "status":
            order = [*STATUSES, None]
            grid = [[order.index(cell_value(r, "status")) for r in row] for row in g["cells"]]
            cmap = ListedColormap([STATUS_COLOUR[s] for s in order])
            ax.imshow(grid, cmap=cmap, vmin=-0.5, vmax=len(order) - 0.5, aspect="auto")
            texts = [[STATUS_MARK[cell_value(r, "status")] for r in row] for row in g["cells"]]
        else:
            vals = [[cell_value(r, spec.value) for r in row] for row in g["cells"]]
            num = [[float(v) if isinstance(v, int | float) and math.isfinite(v) else math.nan
                    for v in row] for row in vals]  # fmt: skip
            im = ax.imshow(num, cmap="viridis", aspect="auto")
            fig.colorbar(im, ax=ax, label=spec.value)
            texts = [
                [(_value_text(v) if v is not None else "-")
                 + ("" if r is None or r["status"] == "passed" else "\n" + STATUS_MARK[r["status"]])
                 for v, r in zip(vr, row, strict=True)]
                for vr, row in zip(vals, g["cells"], strict=True)
            ]  # fmt: skip
        for y in range(nr):
            for x in range(nc):
                ax.text(x, y, texts[y][x], ha="center", va="center", fontsize=8, color="white")
        ax.set_xticks(range(nc), [_param_text(v) for v in g["columns"]])
        ax.set_yticks(range(nr), [_param_text(v) for v in g["rows"]])
        ax.set_xlabel(spec.columns)
        ax.set_ylabel(spec.rows)
        title = f"{sweep.name}: {spec.value}"
        if g["fixed"]:
            title += f"\n{_fixed_label(g['fixed'])}"
        ax.set_title(title, fontsize=9)
        fig.tight_layout()
        p = out_dir / (f"summary_{i}.png" if len(gs) > 1 else "summary.png")
        fig.savefig(p)
        plt.close(fig)
        paths.append(p)
    return paths


def summary_markdown(
    sweep: Sweep,
    results: Sequence[dict[str, Any]],
    meta: dict[str, Any],
    figures: list[Path] | str | None,
) -> str:
    names = sweep.spec.parameters.all_names
    c = counts(results)
    lines = [f"# Sweep {sweep.name}", ""]
    if sweep.spec.description:
        lines += [sweep.spec.description, ""]
    lines += [
        f"Sweep file `{sweep.path}`, {meta.get('total', len(results))} case(s); backend "
        f"{meta.get('backend', '-')}, {meta.get('workers', '-')} worker(s); wall time "
        f"{meta.get('wall_s', 0):.0f} s."
        + (" **Interrupted.**" if meta.get("interrupted") else ""),
        "",
        "| " + " | ".join(STATUSES) + " |",
        "|---" * len(STATUSES) + "|",
        "| " + " | ".join(str(c[s]) for s in STATUSES) + " |",
        "",
    ]  # fmt: skip
    gs = grids(sweep, results)
    if gs:
        spec = sweep.spec.summary
        assert spec is not None
        lines += [f"## {spec.value} over {spec.rows} x {spec.columns}", ""]
        for g in gs:
            if g["fixed"]:
                lines += [f"### {_fixed_label(g['fixed'])}", ""]
            lines += [grid_markdown(sweep, g), ""]
        if isinstance(figures, str):
            lines += [f"({figures})", ""]
        elif figures:
            lines += [f"![grid {i}]({p.name})" for i, p in enumerate(figures)] + [""]
    kpis = list(sweep.spec.kpis)
    lines += ["## Cases", ""]
    lines.append("| case | status | " + " | ".join([*names, *kpis]) + " | failed checks |")
    lines.append("|---" * (3 + len(names) + len(kpis)) + "|")
    for r in sorted(results, key=lambda r: r["index"]):
        vals = [_param_text(r["params"].get(n)) for n in names]
        vals += [_value_text(r.get("kpis", {}).get(k)) for k in kpis]
        why = failed_text(r) or (r.get("failure") or "")
        lines.append(
            f"| [{r['case_id']}](cases/{r['case_id']}/) | {STATUS_MARK[r['status']]} | "
            + " | ".join(vals) + f" | {why.replace('|', '/')} |"
        )  # fmt: skip
    return "\n".join(lines) + "\n"


def write_all(
    sweep: Sweep,
    cases: Sequence[Case],
    results: dict[str, dict[str, Any]],
    out_dir: Path,
    meta: dict[str, Any],
    *,
    figures: bool = True,
) -> dict[str, Path]:
    """Write every output for the finished cases (in case order); returns their paths."""
    ordered = [results[c.case_id] for c in cases if c.case_id in results]
    paths = {
        "csv": out_dir / "results.csv", "json": out_dir / "results.json",
        "junit": out_dir / "junit.xml", "summary": out_dir / "summary.md",
    }  # fmt: skip
    write_csv(sweep, ordered, paths["csv"])
    write_json(sweep, ordered, paths["json"], meta)
    write_junit(sweep, ordered, paths["junit"])
    pngs: list[Path] | str | None = None
    if figures and sweep.spec.summary is not None and ordered:
        pngs = write_heatmaps(sweep, grids(sweep, ordered), out_dir)
    paths["summary"].write_text(summary_markdown(sweep, ordered, meta, pngs))
    if isinstance(pngs, list):
        for i, p in enumerate(pngs):
            paths[f"png{i}"] = p
    return paths
