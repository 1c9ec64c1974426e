# SPDX-License-Identifier: Apache-2.0
"""
``ccc_report BAG... [--out DIR] [--csv] [--magnify M]``: contour-error report of recorded ccc runs.

For each bag: rebuild the path (exact geometry from ``/ccc/path_description``, else the sampled
``/ccc/path`` polyline), align the measured ``/stage/position`` with it
(:mod:`ccc_tools.analysis`), and write to DIR: the paper's figures 5-8 per run (XY path with the
contour error magnified, contour error over time, axial errors over time), with several bags an
overlay of their contour errors and a bar chart, ``report.md`` with one table row per run, and with
``--csv`` the aligned time series per run.

A bag of a suite run under a namespace (``__ns:=/stage2``: ``/stage2/stage/position``, ...) is read
the same way; the namespace is found from the topics, or chosen with ``--namespace`` when a bag
holds several suites.

Exit status 0 when every bag was reported; 1 with one line per bag that has no ccc topics or
cannot be read (nothing is written then); 2 for a wrong command line.
"""

from __future__ import annotations

import argparse
from collections.abc import Sequence
import csv
from dataclasses import dataclass
import json
import math
from pathlib import Path
import re
import sys
from typing import Any, Optional, Union

import numpy as np

from ccc_common import topics as ccc_topics
from ccc_paths.path import ContourPath, SCORED_LABELS
from ccc_tools.analysis import (
    align_run,
    choose_magnification,
    magnified_trace,
    PathGeometry,
    POLYLINE_LABEL,
    PolylinePath,
    RunSeries,
    segment_metrics,
    SegmentMetrics,
)
from ccc_tools.bagio import BagReader, BagReadError

NM = 1e9  # m -> nm, for printing only
DESCRIPTION_TOPIC = "/ccc/path_description"
PATH_TOPIC = "/ccc/path"
POSITION_TOPIC = "/stage/position"
COMMAND_TOPIC = "/stage/command"
CONTOUR_TOPIC = "/ccc/contour_error"
CONFIG_TOPIC = "/ccc/controller_config"
READ_TOPICS = (
    DESCRIPTION_TOPIC,
    PATH_TOPIC,
    POSITION_TOPIC,
    COMMAND_TOPIC,
    CONTOUR_TOPIC,
    CONFIG_TOPIC,
)
WHAT_TO_RECORD = f"record {POSITION_TOPIC} and {DESCRIPTION_TOPIC}"
CSV_COLUMNS = (
    "t",
    "segment",
    "ref_x",
    "ref_y",
    "meas_x",
    "meas_y",
    "e_x",
    "e_y",
    "contour_error",
    "u_x",
    "u_y",
    "controller_eps_n",
)
_RELATIVE = {
    "description": ccc_topics.PATH_DESCRIPTION,
    "path": ccc_topics.PATH,
    "position": ccc_topics.POSITION,
    "command": ccc_topics.COMMAND,
    "contour": ccc_topics.CONTOUR_ERROR,
    "config": ccc_topics.CONTROLLER_CONFIG,
}


def topic_names(namespace: str = "") -> dict[str, str]:
    """Name what the report reads, keyed by role, as in ``namespace`` ("": the root)."""
    return {role: ccc_topics.resolve(name, namespace) for role, name in _RELATIVE.items()}


def _what_to_record(names: dict[str, str]) -> str:
    return f"record {names['position']} and {names['description']}"


@dataclass(frozen=True)
class Run:
    """
    One analysed bag.

    Its name, run label (``<preset> <pi|pi+ccc>`` or the bag name), where the geometry came from,
    the aligned series, the statistics per scored label (last row: ``all``).
    """

    bag: Path
    name: str
    label: str
    geometry_source: str
    path: PathGeometry
    series: RunSeries
    metrics: list[SegmentMetrics]
    notes: tuple[str, ...]

    @property
    def overall(self) -> SegmentMetrics:
        return self.metrics[-1]

    @property
    def scored(self) -> np.ndarray:
        """Boolean mask (N,) of the samples on scored segments."""
        return np.isin(self.series.label, [m.label for m in self.metrics[:-1]])


def _stamp_ns(stamp: Any) -> int:
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


def _bag_name(path: Path) -> str:
    return path.name if path.is_dir() else path.stem


def _found(reader: BagReader) -> str:
    topics = [t.name for t in reader.info.topics if t.message_count > 0]
    return ", ".join(topics) if topics else "no messages"


def _namespace(reader: BagReader, bag: Path, namespace: Optional[str]) -> str:
    """
    Choose the namespace whose topics are read: ``namespace`` if given, else the only one.

    A bag recorded from two suites at once holds both; guessing one would score the wrong stage.
    """
    present = reader.info.ccc_namespaces()
    if namespace is not None:
        wanted = ccc_topics.normalize_namespace(namespace)
        if wanted not in present:
            shown = ", ".join(ns or "/" for ns in present) or "none"
            raise BagReadError(
                f"{bag}: no ccc topics under namespace {wanted or '/'} "
                f"(ccc namespaces in the bag: {shown})"
            )
        return wanted
    if not present:
        raise BagReadError(f"{bag}: no ccc topics (found: {_found(reader)}); {WHAT_TO_RECORD}")
    if len(present) > 1:
        shown = ", ".join(ns or "/" for ns in present)
        raise BagReadError(
            f"{bag}: ccc topics of several suites ({shown}); choose one with --namespace"
        )
    return present[0]


def load_run(bag: Union[str, Path], namespace: Optional[str] = None) -> Run:
    """
    Read and analyse one bag; raises :class:`BagReadError` (one line) if it cannot be reported.

    ``namespace`` (``stage2``, ``/stage2``; ``""`` for the root) picks one suite's topics; None
    finds it from the topics in the bag.
    """
    bag = Path(bag)
    with BagReader(bag) as reader:
        names = topic_names(_namespace(reader, bag, namespace))
        data = _collect(reader, bag, names)
        found = _found(reader)
        bag_notes = reader.info.notes
    if not data["positions"]:
        raise BagReadError(
            f"{bag}: no {names['position']} messages (found: {found}); {_what_to_record(names)}"
        )
    notes = list(bag_notes)
    geometry, source, preset = _geometry(bag, data, notes, found, names)
    controller = _controller_label(data["configs"], notes)
    label = " ".join(part for part in (preset, controller) if part) or _bag_name(bag)
    stamps = np.array([s for s, _ in data["positions"]], dtype=np.int64)
    positions = np.array([p for _, p in data["positions"]], dtype=float).reshape(-1, 2)
    commands, contours = data["commands"], data["contours"]
    try:
        series = align_run(
            geometry,
            stamps,
            positions,
            command_stamps_ns=np.array([s for s, _ in commands], dtype=np.int64),
            commands=np.array([c for _, c in commands], dtype=float).reshape(-1, 2),
            contour_stamps_ns=np.array([s for s, _ in contours], dtype=np.int64),
            contour_eps_n=np.array([z for _, z in contours], dtype=float),
        )
        scored = SCORED_LABELS if source == names["description"] else (POLYLINE_LABEL,)
        metrics = segment_metrics(series, scored)
    except ValueError as error:
        raise BagReadError(f"{bag}: cannot score the run ({error})") from None
    return Run(bag, _bag_name(bag), label, source, geometry, series, metrics, tuple(notes))


def _collect(reader: BagReader, bag: Path, names: dict[str, str]) -> dict[str, list[Any]]:
    data: dict[str, list[Any]] = {
        key: []
        for key in ("descriptions", "paths", "positions", "commands", "contours", "configs")
    }
    role = {topic: key for key, topic in names.items()}
    try:
        for raw, message in reader.messages(tuple(names.values())):
            kind = role[raw.topic]
            if kind == "position":
                data["positions"].append(
                    (_stamp_ns(message.header.stamp), (message.point.x, message.point.y))
                )
            elif kind == "command":
                data["commands"].append(
                    (_stamp_ns(message.header.stamp), (message.vector.x, message.vector.y))
                )
            elif kind == "contour":
                data["contours"].append((_stamp_ns(message.header.stamp), message.vector.z))
            elif kind == "description":
                data["descriptions"].append(message.data)
            elif kind == "config":
                data["configs"].append(message.data)
            else:
                data["paths"].append(message)
    except AttributeError as error:
        raise BagReadError(
            f"{bag}: a ccc topic has an unexpected message type ({error}); record the types of "
            "docs/interfaces.md"
        ) from None
    return data


def _geometry(
    bag: Path, data: dict[str, list[Any]], notes: list[str], found: str, names: dict[str, str]
) -> tuple[PathGeometry, str, str]:
    """(geometry, its topic, preset or '') of the last description, else the last sampled path."""
    description_topic, path_topic = names["description"], names["path"]
    if data["descriptions"]:
        if len(data["descriptions"]) > 1:
            notes.append(
                f"{len(data['descriptions'])} path descriptions in the bag; scored against the "
                "last one"
            )
        try:
            description = json.loads(data["descriptions"][-1])
            geometry = ContourPath.from_dict(
                {k: description[k] for k in ("format", "t0", "segments") if k in description}
            )
        except (json.JSONDecodeError, ValueError, TypeError) as error:
            raise BagReadError(
                f"{bag}: {description_topic} is not a ccc_path/1 path description "
                f"({error}); record it from the trajectory_publisher"
            ) from None
        preset = description.get("preset", "")
        return geometry, description_topic, preset if isinstance(preset, str) else ""
    if data["paths"]:
        poses = data["paths"][-1].poses
        if poses:
            notes.append(
                f"no {description_topic}: scored against the sampled {path_topic} "
                "polyline (no segment labels, so the whole path span is one segment "
                f"'{POLYLINE_LABEL}')"
            )
            times = np.array([_stamp_ns(p.header.stamp) for p in poses], dtype=np.int64) / 1e9
            vertices = np.array(
                [(p.pose.position.x, p.pose.position.y) for p in poses], dtype=float
            )
            try:
                return PolylinePath(times, vertices), path_topic, ""
            except ValueError as error:
                raise BagReadError(f"{bag}: {path_topic} is not usable ({error})") from None
    raise BagReadError(
        f"{bag}: no {description_topic} or {path_topic} message (found: {found}); "
        f"{_what_to_record(names)}"
    )


def _controller_label(configs: list[str], notes: list[str]) -> str:
    """'pi+ccc' / 'pi' from ``cross_coupling`` in the last controller configuration, else ''."""
    flags: list[bool] = []
    for text in configs:
        try:
            value = json.loads(text).get("cross_coupling")
        except (json.JSONDecodeError, AttributeError, TypeError):
            continue
        if isinstance(value, bool):
            flags.append(value)
    if not flags:
        return ""
    if len(set(flags)) > 1:
        notes.append(
            "cross_coupling changed during the recording; labelled by the last configuration"
        )
    return "pi+ccc" if flags[-1] else "pi"


def _unique_slugs(runs: Sequence[Run]) -> list[str]:
    slugs: list[str] = []
    for run in runs:
        base = re.sub(r"[^A-Za-z0-9]+", "_", run.label.replace("+", "_plus_")).strip("_") or "run"
        slug, number = base, 2
        while slug in slugs:
            slug, number = f"{base}_{number}", number + 1
        slugs.append(slug)
    return slugs


def _display_labels(runs: Sequence[Run]) -> list[str]:
    """Run labels, with the bag name added where two runs would otherwise share one."""
    labels = [run.label for run in runs]
    return [
        f"{run.label} ({run.name})" if labels.count(run.label) > 1 else run.label for run in runs
    ]


def write_csv(run: Run, file: Path) -> None:
    """The aligned series, one row per measurement: columns CSV_COLUMNS, SI units (s, m, V)."""
    series = run.series
    axial = series.axial_error
    with file.open("w", newline="") as handle:
        writer = csv.writer(handle)
        writer.writerow(CSV_COLUMNS)
        for k in range(len(series)):
            writer.writerow(
                [
                    repr(float(series.t[k])),
                    series.label[k],
                    *(repr(float(v)) for v in series.reference[k]),
                    *(repr(float(v)) for v in series.measured[k]),
                    *(repr(float(v)) for v in axial[k]),
                    repr(float(series.contour_error[k])),
                    *(repr(float(v)) for v in series.command[k]),
                    repr(float(series.controller_eps_n[k])),
                ]
            )


def _nm(value: float) -> str:
    return "-" if math.isnan(value) else f"{value * NM:.3f}"


def _metric_cells(m: SegmentMetrics) -> list[str]:
    return [
        str(m.samples),
        _nm(m.contour_max),
        _nm(m.contour_rms),
        _nm(m.axial_x_max),
        _nm(m.axial_x_rms),
        _nm(m.axial_y_max),
        _nm(m.axial_y_rms),
        _nm(m.controller_max),
        _nm(m.controller_rms),
    ]


_METRIC_HEADER = [
    "samples",
    "max ε (nm)",
    "RMS ε (nm)",
    "max abs e_x (nm)",
    "RMS e_x (nm)",
    "max abs e_y (nm)",
    "RMS e_y (nm)",
    "controller max abs ε_n (nm)",
    "controller RMS ε_n (nm)",
]


def _table(header: list[str], rows: list[list[str]]) -> list[str]:
    return [
        "| " + " | ".join(header) + " |",
        "|" + "|".join(" --- " for _ in header) + "|",
        *("| " + " | ".join(row) + " |" for row in rows),
    ]


def write_markdown(
    runs: Sequence[Run], figures: dict[str, list[str]], csv_files: dict[str, str], file: Path
) -> None:
    """
    ``report.md``.

    ``figures`` and ``csv_files`` are keyed by each run's slug (``_unique_slugs``: bag names can
    repeat), the comparison figures by ''.
    """
    labels = _display_labels(runs)
    slugs = _unique_slugs(runs)
    scored = list(dict.fromkeys(m.label for run in runs for m in run.metrics[:-1]))
    lines = [
        "# ccc contour-error report",
        "",
        "Contour error ε: exact distance from each measured position (`/stage/position`) to the "
        "path segment the "
        "reference is on, computed by this report from the recorded path geometry; axial errors e "
        "= P(t) - A "
        'with P the path at the measurement\'s stamp; "controller ε_n": the signed contour error '
        "the controller "
        "published on `/ccc/contour_error` for the same samples. Only samples on the scored "
        "segments "
        f"({', '.join(scored)}) count.",
        "",
        "## Runs (all scored segments)",
        "",
    ]
    lines += _table(
        ["run", "bag", "geometry"] + _METRIC_HEADER,
        [
            [label, f"`{run.name}`", f"`{run.geometry_source}`"] + _metric_cells(run.overall)
            for label, run in zip(labels, runs)
        ],
    )
    lines += ["", "## Per segment", ""]
    lines += _table(
        ["run", "segment"] + _METRIC_HEADER,
        [
            [label, m.label] + _metric_cells(m)
            for label, run in zip(labels, runs)
            for m in run.metrics[:-1]
        ],
    )
    for label, run, slug in zip(labels, runs, slugs):
        lines += ["", f"## {label}", "", f"Bag: `{run.bag}`", ""]
        lines += [f"- {note}" for note in run.notes]
        if run.notes:
            lines.append("")
        if slug in csv_files:
            lines += [f"Aligned time series: [{csv_files[slug]}]({csv_files[slug]})", ""]
        lines += [f"![{name}]({name})" for name in figures.get(slug, [])]
    if "" in figures:
        lines += ["", "## Comparison", ""] + [f"![{name}]({name})" for name in figures[""]]
    file.write_text("\n".join(lines) + "\n", encoding="utf-8")


def _plot_module() -> Any:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _shade_segments(axes: Any, run: Run) -> None:
    series, scored = run.series, run.scored
    for m in run.metrics[:-1]:
        t = series.t[series.label == m.label]
        axes.axvspan(t.min(), t.max(), alpha=0.08, color="C2" if m.label == "circle" else "C4")
        axes.text(
            t.min(), 1.0, f" {m.label}", transform=axes.get_xaxis_transform(), va="top", fontsize=8
        )
    axes.set_xlim(series.t[scored].min(), series.t[scored].max())


def _finish_time_figure(
    figure: Any, axes: Any, run: "Run", ylabel: str, title: str, target: Path
) -> None:
    """
    Segment shading, labels, legend, save and close.

    What every time-series figure of a run shares.
    """
    _shade_segments(axes, run)
    axes.set(xlabel="t since path start (s)", ylabel=ylabel, title=title)
    axes.legend(loc="upper right", fontsize=8)
    figure.tight_layout()
    figure.savefig(target, dpi=120)
    _plot_module().close(figure)


def plot_run(run: Run, out: Path, slug: str, magnification: Optional[float]) -> list[str]:
    """
    Figures 5/6 (XY with magnified error), 7/8 (contour error) and the axial errors of one run.

    File names.
    """
    plt = _plot_module()
    series, scored = run.series, run.scored
    t = series.t[scored]
    reference = series.reference[scored]
    measured = series.measured[scored]
    dense_t = np.linspace(t.min(), t.max(), 4 * t.size) + run.path.t0
    vertices = np.asarray(run.path.sample(dense_t).position, dtype=float)
    dense_label = np.asarray(run.path.label_at(dense_t)).astype(str)
    extent = float(np.max(np.ptp(vertices, axis=0)))
    factor = magnification or choose_magnification(run.overall.contour_max, extent)
    # Each sample is magnified from the segment it is scored against, as its contour error is.
    trace = np.empty_like(measured)
    for m in run.metrics[:-1]:
        rows = series.label[scored] == m.label
        trace[rows] = magnified_trace(vertices[dense_label == m.label], measured[rows], factor)
    names = [f"{slug}_xy.png", f"{slug}_contour_error.png", f"{slug}_axial_error.png"]

    figure, axes = plt.subplots(figsize=(6.4, 6.0))
    axes.plot(vertices[:, 0] * 1e6, vertices[:, 1] * 1e6, "k-", lw=1.0, label="commanded path")
    axes.plot(
        trace[:, 0] * 1e6,
        trace[:, 1] * 1e6,
        "C3-",
        lw=0.8,
        label=f"actual, contour error magnified x{factor:g}",
    )
    axes.set(
        xlabel="x (µm)",
        ylabel="y (µm)",
        title=f"{run.label}: commanded vs actual path",
        aspect="equal",
    )
    axes.ticklabel_format(useOffset=False)
    axes.legend(loc="upper left", fontsize=8)  # a corner: the circle leaves them empty
    figure.tight_layout()
    figure.savefig(out / names[0], dpi=120)
    plt.close(figure)

    figure, axes = plt.subplots(figsize=(8.0, 3.6))
    axes.plot(
        t, series.contour_error[scored] * NM, "C0-", lw=0.8, label="exact ε (from /stage/position)"
    )
    controller = np.abs(series.controller_eps_n[scored]) * NM
    if np.any(np.isfinite(controller)):
        axes.plot(
            t,
            controller,
            "C1-",
            lw=0.6,
            alpha=0.8,
            label="controller abs ε_n (/ccc/contour_error)",
        )
    _finish_time_figure(
        figure, axes, run, "contour error (nm)", f"{run.label}: contour error", out / names[1]
    )

    figure, axes = plt.subplots(figsize=(8.0, 3.6))
    axial = (reference - measured) * NM
    axes.plot(t, axial[:, 0], "C0-", lw=0.8, label="e_x = P_x - A_x")
    axes.plot(t, axial[:, 1], "C3-", lw=0.8, label="e_y = P_y - A_y")
    _finish_time_figure(
        figure, axes, run, "axial error (nm)", f"{run.label}: axial errors", out / names[2]
    )
    return names


def plot_comparison(runs: Sequence[Run], out: Path) -> list[str]:
    """Contour error of every run over time since its first scored sample; max/RMS bars per run."""
    plt = _plot_module()
    labels = _display_labels(runs)
    names = ["compare_contour_error.png", "compare_bars.png"]
    figure, axes = plt.subplots(figsize=(8.0, 3.6))
    for label, run in zip(labels, runs):
        t = run.series.t[run.scored]
        axes.plot(t - t.min(), run.series.contour_error[run.scored] * NM, lw=0.8, label=label)
    axes.set(
        xlabel="t since the first scored sample (s)",
        ylabel="contour error ε (nm)",
        title="contour error, all runs",
    )
    axes.legend(loc="upper right", fontsize=8)
    figure.tight_layout()
    figure.savefig(out / names[0], dpi=120)
    plt.close(figure)

    figure, axes = plt.subplots(figsize=(max(4.0, 1.6 * len(runs) + 2.0), 3.6))
    position = np.arange(len(runs))
    axes.bar(position - 0.2, [run.overall.contour_max * NM for run in runs], 0.4, label="max ε")
    axes.bar(position + 0.2, [run.overall.contour_rms * NM for run in runs], 0.4, label="RMS ε")
    axes.set_xticks(position, labels, rotation=15, fontsize=8)
    axes.set(ylabel="contour error (nm)", title="contour error on the scored segments")
    axes.legend(fontsize=8)
    figure.tight_layout()
    figure.savefig(out / names[1], dpi=120)
    plt.close(figure)
    return names


def write_report(
    runs: Sequence[Run],
    out: Path,
    *,
    export_csv: bool = False,
    magnification: Optional[float] = None,
) -> Path:
    """
    Write figures, optional CSVs and ``report.md`` for the runs to ``out``.

    Returns the report file.
    """
    out.mkdir(parents=True, exist_ok=True)
    figures: dict[str, list[str]] = {}
    csv_files: dict[str, str] = {}
    for run, slug in zip(runs, _unique_slugs(runs)):
        figures[slug] = plot_run(run, out, slug, magnification)
        if export_csv:
            csv_files[slug] = f"{slug}.csv"
            write_csv(run, out / csv_files[slug])
    if len(runs) > 1:
        figures[""] = plot_comparison(runs, out)
    report = out / "report.md"
    write_markdown(runs, figures, csv_files, report)
    return report


def _positive_factor(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"magnification must be a number, got {text!r}") from None
    if not math.isfinite(value) or value <= 0.0:
        raise argparse.ArgumentTypeError(f"magnification must be finite and > 0, got {text!r}")
    return value


def summary_table(runs: Sequence[Run]) -> str:
    """The terminal form of the report's run table (nm, all scored segments)."""
    header = (
        f"{'run':<24}{'samples':>8}{'max ε':>10}{'RMS ε':>10}{'max |e_x|':>11}{'max |e_y|':>11}"
        f"{'ctrl max ε_n':>14}"
    )
    lines = [
        header,
        f"{'':<32}{'(nm)':>10}{'(nm)':>10}{'(nm)':>11}{'(nm)':>11}{'(nm)':>14}",
        "-" * len(header),
    ]
    for run in runs:
        m = run.overall
        lines.append(
            f"{run.label:<24}{m.samples:>8}{m.contour_max * NM:>10.2f}{m.contour_rms * NM:>10.2f}"
            f"{m.axial_x_max * NM:>11.2f}{m.axial_y_max * NM:>11.2f}{m.controller_max * NM:>14.2f}"
        )
    return "\n".join(lines)


def main(argv: Optional[Sequence[str]] = None) -> int:
    parser = argparse.ArgumentParser(
        prog="ccc_report",
        description="Contour-error report (figures, report.md, optional CSV) of bags of ccc runs.",
    )
    parser.add_argument(
        "bags", nargs="+", metavar="BAG", help="bag folder, or bare .mcap / .db3 file"
    )
    parser.add_argument(
        "--out",
        type=Path,
        default=Path("ccc_report"),
        help="output folder (default: ./ccc_report)",
    )
    parser.add_argument(
        "--csv", action="store_true", help="also export the aligned time series of each run as CSV"
    )
    parser.add_argument(
        "--magnify",
        type=_positive_factor,
        default=None,
        help="error magnification of the XY figure (default: chosen per run, 1-2-5 series)",
    )
    parser.add_argument(
        "--namespace",
        default=None,
        metavar="NS",
        help="read the suite recorded under this namespace (e.g. stage2; '/' for "
        "the root); default: the only one in the bag",
    )
    args = parser.parse_args(argv)
    runs: list[Run] = []
    failed = False
    for bag in args.bags:
        try:
            runs.append(load_run(bag, args.namespace))
        except BagReadError as error:
            print(str(error), file=sys.stderr)
            failed = True
    if failed:
        return 1
    report = write_report(runs, args.out, export_csv=args.csv, magnification=args.magnify)
    print(summary_table(runs))
    print(f"report: {report}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
