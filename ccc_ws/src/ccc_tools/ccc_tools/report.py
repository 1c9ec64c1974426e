# SPDX-License-Identifier: Apache-2.0
"""
``ccc_report BAG... [--out DIR] [--csv] [--magnify M]``: contour-error report of recorded ccc runs.

For each bag: rebuild the path (exact geometry from ``/ccc/path_description``, else the sampled
``/ccc/path`` polyline), align the measured ``/stage/position`` with it
(:mod:`ccc_tools.analysis`), and write to DIR: the paper's figures 5-8 per run (XY path with the
contour error magnified, contour error over time, axial errors over time), with several bags an
overlay of their contour errors and a bar chart, ``report.md`` with one table row per run, and with
``--csv`` the aligned time series per run.

Any path is scored against its exact segments (programs of thousands of lines and arcs through
:class:`ccc_tools.analysis.SegmentIndex`). The XY figure draws the path's own segments (arcs as
arcs, unscored moves dashed grey) and the contour error magnified M times normal to the path, as
a line for the filtered position A_f = P - MA(P - A) (a centred, zero-phase moving average of the
axial error over ``analysis.FILTER_WINDOW``, 9 ms at 1 kHz) and as faint dots for the raw
samples; M (the 1-2-5 series, from the error and ``analysis.feature_size``) and the window are in
the legend and in report.md. A path with a planned speed profile (the reference speed varies
within a scored segment) also gets ``<run>_speed.png``: planned and measured speed over time.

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
from ccc_common.cdr import stamped_xyz, STAMPED_XYZ_TYPES
from ccc_paths.path import ContourPath, DwellSegment, SCORED_LABELS
from ccc_paths.repetition import TrialPlan
from ccc_tools.analysis import (
    align_run,
    central_speed,
    choose_magnification,
    feature_size,
    filtered_positions,
    nearest_on_path,
    PathGeometry,
    POLYLINE_LABEL,
    PolylinePath,
    RunSeries,
    segment_metrics,
    segment_outline,
    SegmentMetrics,
    trial_metrics,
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
    #: messages metadata.yaml lists that the bag does not hold, and what to say about it
    lost_messages: int = 0
    warnings: tuple[str, ...] = ()
    #: per trial of a repeated path (ccc_paths.repetition), the scored statistics; () otherwise
    trials: tuple[SegmentMetrics, ...] = ()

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
        lost = reader.info.lost_messages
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
        trials = _trials(data["descriptions"], series, scored, notes)
    except ValueError as error:
        raise BagReadError(f"{bag}: cannot score the run ({error})") from None
    warnings = tuple(note for note in bag_notes if "are not in the storage files" in note)
    return Run(
        bag, _bag_name(bag), label, source, geometry, series, metrics, tuple(notes),
        lost_messages=lost, warnings=tuple(f"{bag}: {w}" for w in warnings), trials=trials,
    )


def _trials(
    descriptions: list[str], series: RunSeries, scored: Sequence[str], notes: list[str]
) -> tuple[SegmentMetrics, ...]:
    """The statistics per trial when the path description says the path was repeated."""
    if not descriptions:
        return ()
    try:
        description = json.loads(descriptions[-1])
        trials = description.get("trials")
        if not trials:
            return ()
        plan = TrialPlan.from_dict(trials)
        rate = float(description["sample_rate"])
        first_ns = int(description["t0_ns"]) + round(plan.first_sample(rate) * 1e9 / rate)
    except (ValueError, KeyError, TypeError, AttributeError) as error:
        notes.append(f"trials not scored: {error}")
        return ()
    if plan.repetitions < 2:
        return ()
    trial_ns = plan.samples_per_trial(rate) * 1e9 / rate
    return tuple(trial_metrics(series, first_ns, trial_ns, plan.repetitions, scored))


def _collect(reader: BagReader, bag: Path, names: dict[str, str]) -> dict[str, list[Any]]:
    """
    The ccc topics' contents, by kind.

    The sample streams (position, command, contour error) are hundreds of thousands of
    PointStamped / Vector3Stamped: read from their bytes (:func:`ccc_common.cdr.stamped_xyz`), not
    decoded into objects, which took most of a report's time.
    """
    data: dict[str, list[Any]] = {
        key: []
        for key in ("descriptions", "paths", "positions", "commands", "contours", "configs")
    }
    role = {topic: key for key, topic in names.items()}
    streams = {"position": data["positions"], "command": data["commands"]}
    contours = data["contours"]
    others: set[str] = set()
    for raw in reader.raw_messages(tuple(names.values())):
        kind = role[raw.topic]
        if kind not in ("position", "command", "contour"):
            others.add(raw.topic)
            continue
        if raw.msgtype not in STAMPED_XYZ_TYPES:
            raise BagReadError(
                f"{bag}: {raw.topic} has type {raw.msgtype}, not PointStamped or "
                "Vector3Stamped; record the types of docs/interfaces.md"
            )
        try:
            stamp_ns, x, y, z = stamped_xyz(raw.data)
        except ValueError as error:
            raise BagReadError(
                f"{bag}: a {raw.msgtype} message on {raw.topic} does not decode ({error}); the "
                "bag is corrupt, record it again"
            ) from None
        if kind == "contour":
            contours.append((stamp_ns, z))
        else:
            streams[kind].append((stamp_ns, (x, y)))
    if not others:
        return data
    try:
        for raw, message in reader.messages(tuple(others)):
            kind = role[raw.topic]
            if kind == "description":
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
    runs: Sequence[Run],
    figures: dict[str, list[str]],
    csv_files: dict[str, str],
    file: Path,
    xy_notes: Optional[dict[str, str]] = None,
) -> None:
    """
    ``report.md``.

    ``figures``, ``csv_files`` and ``xy_notes`` (what each XY figure shows) are keyed by each
    run's slug (``_unique_slugs``: bag names can repeat), the comparison figures by ''.
    """
    xy_notes = xy_notes or {}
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
        "XY figures: the path's own segments (arcs as arcs; segments that are not scored dashed "
        "grey), the contour error magnified M times drawn normal to the path (F + M (A - F), F "
        "the nearest path point) for the raw samples (faint dots) and, as a line, for the "
        "filtered position A_f = P - MA(P - A): the reference minus a centred (zero-phase) "
        "moving average of the axial error, which removes sensor noise without cutting the "
        "path's corners. M and the window are in each legend and below; the tables score the "
        "raw samples.",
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
        if slug in xy_notes:
            lines += [xy_notes[slug], ""]
        if run.trials:
            lines += _table(
                ["trial", "max ε (nm)", "RMS ε (nm)", "max abs e_x (nm)", "max abs e_y (nm)"],
                [
                    [m.label.split()[-1], _nm(m.contour_max), _nm(m.contour_rms),
                     _nm(m.axial_x_max), _nm(m.axial_y_max)]
                    for m in run.trials
                ],
            ) + [""]
        lines += [f"![{name}]({name})" for name in figures.get(slug, [])]
    if "" in figures:
        lines += ["", "## Comparison", ""] + [f"![{name}]({name})" for name in figures[""]]
    file.write_text("\n".join(lines) + "\n", encoding="utf-8")


def _plot_module() -> Any:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


MAX_SHADED_RUNS = 40  # more runs of scored samples than this (a program's strokes): no shading
PLANNED_SPEED_VARIATION = 1e-6  # relative change of |dP/dt| within a segment that is a profile
_SHADE_COLOURS = {"circle": "C2"}


def _label_runs(labels: np.ndarray) -> list[tuple[int, int, str]]:
    """(first, last + 1, label) of each run of consecutive equal labels."""
    if labels.size == 0:
        return []
    change = np.flatnonzero(labels[1:] != labels[:-1]) + 1
    starts = np.concatenate(([0], change))
    ends = np.concatenate((change, [labels.size]))
    return [(int(s), int(e), str(labels[s])) for s, e in zip(starts, ends)]


def _scored_span(run: Run) -> slice:
    """From the first to the last scored sample (the time figures' range)."""
    rows = np.flatnonzero(run.scored)
    return slice(int(rows[0]), int(rows[-1]) + 1)


def _scored_only(run: Run, values: np.ndarray) -> np.ndarray:
    """``values`` over the scored span with NaN on unscored samples (so lines break there)."""
    span = _scored_span(run)
    shown = np.array(values[span], dtype=float)
    shown[~run.scored[span]] = np.nan
    return shown


def _shade_segments(axes: Any, run: Run) -> None:
    series, span = run.series, _scored_span(run)
    t, labels = series.t[span], series.label[span]
    scored = {m.label for m in run.metrics[:-1]}
    runs = [r for r in _label_runs(labels) if r[2] in scored]
    named: set[str] = set()
    for first, end, label in runs:
        if len(runs) <= MAX_SHADED_RUNS:
            axes.axvspan(t[first], t[end - 1], alpha=0.08, color=_SHADE_COLOURS.get(label, "C4"))
        if label not in named:
            named.add(label)
            axes.text(
                t[first],
                1.0,
                f" {label}",
                transform=axes.get_xaxis_transform(),
                va="top",
                fontsize=8,
            )
    axes.set_xlim(t[0], t[-1])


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


@dataclass(frozen=True)
class XYView:
    """
    What the XY figure of one run draws, over its scored samples (SI units).

    magnification M (the legend's x M); the moving average's window_samples n and window (s);
    filtered (N_s, 2) the filtered positions A_f (analysis.filtered_positions) and
    filtered_error (N_s,) their exact contour error |A_f - F_f| (m); raw_trace and
    filtered_trace (N_s, 2) F + M (A - F) with F the nearest point of the scored segments (the
    error drawn normal to the path, M times); scored_outlines / unscored_outlines the path's
    segments as point lists (m, arcs finely sampled); unscored_labels their labels; extent (m) the
    size M is chosen against (analysis.feature_size of the scored segments: the larger side of
    their bounding box, at most the diameter of a circle that is a main feature).
    """

    magnification: float
    window_samples: int
    window: float
    filtered: np.ndarray
    filtered_error: np.ndarray
    raw_trace: np.ndarray
    filtered_trace: np.ndarray
    scored_outlines: list[np.ndarray]
    unscored_outlines: list[np.ndarray]
    unscored_labels: tuple[str, ...]
    extent: float

    @property
    def legend(self) -> str:
        """The filtered trace's legend: magnification and filter, stated."""
        return (
            f"contour error x{self.magnification:g} of the filtered position "
            f"({self.window * 1e3:.3g} ms centred moving average, {self.window_samples} samples)"
        )


def _outlines(path: PathGeometry) -> tuple[list[np.ndarray], list[np.ndarray], tuple[str, ...]]:
    """
    Scored and unscored segment outlines (m) and the unscored labels, in path order.

    A sampled polyline (no description) is one scored outline, its vertices.
    """
    if isinstance(path, PolylinePath):
        return [path.vertices], [], ()
    if not isinstance(path, ContourPath):
        raise ValueError(f"cannot draw a {type(path).__name__}: need a ContourPath or polyline")
    scored, unscored, labels = [], [], []
    for segment in path.segments:
        if isinstance(segment, DwellSegment):
            continue
        if segment.label in SCORED_LABELS:
            scored.append(segment_outline(segment))
        else:
            unscored.append(segment_outline(segment))
            labels.append(segment.label)
    return scored, unscored, tuple(dict.fromkeys(labels))


def xy_view(run: Run, magnification: Optional[float] = None) -> XYView:
    """
    The XY figure's content: exact outlines, filtered error, traces, magnification.

    M is ``magnification`` or choose_magnification(max filtered error, extent): the filtered
    error, not the raw one, whose maximum is sensor noise on a well-tracked path.
    """
    series, scored = run.series, run.scored
    # Scored samples are averaged only with scored neighbours: an unscored move (or the stage
    # parked after the end) does not leak into the scored error.
    filtered_all, samples = filtered_positions(
        series.t, series.reference, series.measured, groups=scored
    )
    steps = np.diff(series.t)
    period = float(np.median(steps)) if steps.size else 0.0
    filtered, labels = filtered_all[scored], series.label[scored]
    foot = np.empty_like(filtered)
    error = np.empty(filtered.shape[0])
    for m in run.metrics[:-1]:
        rows = labels == m.label
        foot[rows], error[rows] = nearest_on_path(run.path, filtered[rows], [m.label])
    scored_outlines, unscored_outlines, unscored_labels = _outlines(run.path)
    if isinstance(run.path, PolylinePath):
        extent = float(np.max(np.ptp(run.path.vertices, axis=0)))
    else:
        segments = run.path.segments  # type: ignore[attr-defined]
        extent = feature_size([s for s in segments if s.label in SCORED_LABELS])
    factor = magnification or choose_magnification(float(np.max(error)), extent)
    raw_foot = series.contour_foot[scored]
    return XYView(
        magnification=factor,
        window_samples=samples,
        window=samples * period,
        filtered=filtered,
        filtered_error=error,
        raw_trace=raw_foot + factor * (series.measured[scored] - raw_foot),
        filtered_trace=foot + factor * (filtered - foot),
        scored_outlines=scored_outlines,
        unscored_outlines=unscored_outlines,
        unscored_labels=unscored_labels,
        extent=extent,
    )


def xy_note(view: XYView) -> str:
    """One line of report.md on what the XY figure shows (magnification, filter, its error)."""
    error = view.filtered_error
    return (
        f"XY figure: contour error magnified x{view.magnification:g} (path size "
        f"{view.extent * 1e6:.3g} µm); filtered position: {view.window_samples}-sample "
        f"({view.window * 1e3:.3g} ms) centred moving average of the axial error; its contour "
        f"error max {np.max(error) * NM:.3f} nm, RMS {np.sqrt(np.mean(error**2)) * NM:.3f} nm."
    )


def _broken_at_gaps(run: Run, points: np.ndarray) -> np.ndarray:
    """
    The scored samples' points with a NaN row where the line must not join two of them.

    Where unscored samples lie between them, or the label changes (line to circle: the traces
    of two segments, each magnified from its own).
    """
    rows = np.flatnonzero(run.scored)
    labels = run.series.label[rows]
    gaps = np.flatnonzero((np.diff(rows) > 1) | (labels[1:] != labels[:-1])) + 1
    return np.insert(points, gaps, np.nan, axis=0)


def planned_speed(run: Run) -> Optional[tuple[np.ndarray, np.ndarray]]:
    """
    Reference speed |dP/dt| (m/s) over the scored span if the path plans its speed.

    That is: a scored segment has a time law other than "constant" (a planner's "planned" feed
    profile, "smooth" blends) or its speed varies within it; the paper's constant-speed segments
    give None. Returns (speed, segment index) per sample of the span, NaN on unscored samples.
    """
    if not isinstance(run.path, ContourPath):
        return None
    span = _scored_span(run)
    sample = run.path.sample(run.series.stamp_ns[span] / 1e9)
    speed = np.hypot(sample.velocity[:, 0], sample.velocity[:, 1])
    mask = run.scored[span]
    segment = sample.segment_index[mask]
    if segment.size == 0:
        return None
    order = np.argsort(segment, kind="stable")
    ordered, values = segment[order], speed[mask][order]
    starts = np.flatnonzero(np.concatenate(([True], ordered[1:] != ordered[:-1])))
    spread = np.maximum.reduceat(values, starts) - np.minimum.reduceat(values, starts)
    profiled = any(
        run.path.segments[int(i)].profile != "constant" for i in ordered[starts]
    )
    varies = np.any(spread > PLANNED_SPEED_VARIATION * max(float(np.max(values)), 1e-300))
    if not (profiled or varies):
        return None
    speed[~mask] = np.nan
    return speed, sample.segment_index


def plot_run(
    run: Run,
    out: Path,
    slug: str,
    magnification: Optional[float],
    view: Optional[XYView] = None,
) -> list[str]:
    """
    Figures 5/6 (XY with magnified error), 7/8 (contour error), the axial errors of one run.

    Plus the reference and measured speed when the path carries a planned speed profile. Returns
    the file names.
    """
    plt = _plot_module()
    from matplotlib.collections import LineCollection

    view = view or xy_view(run, magnification)
    series = run.series
    names = [f"{slug}_xy.png", f"{slug}_contour_error.png", f"{slug}_axial_error.png"]
    um = 1e6

    # The view frames the scored path and its magnified error; unscored moves (an approach from
    # the origin) are clipped rather than shrinking it. The axes take the frame's shape.
    framed = np.concatenate([*view.scored_outlines, view.filtered_trace]) * um
    low, high = framed.min(axis=0), framed.max(axis=0)
    margin = 0.06 * float(np.max(high - low))
    low, high = low - margin, high + margin
    width, legend_band = 6.4, 0.95  # in
    aspect = float(np.clip((high[1] - low[1]) / max(high[0] - low[0], 1e-300), 0.3, 1.4))
    height = 0.82 * width * aspect + 0.9 + legend_band  # axes, title and labels, legend
    figure, axes = plt.subplots(figsize=(width, height))
    if view.unscored_outlines:
        axes.add_collection(
            LineCollection(
                [o * um for o in view.unscored_outlines],
                colors="0.55",
                linestyles="--",
                linewidths=0.8,
                label=f"not scored ({', '.join(view.unscored_labels)})",
            )
        )
    axes.add_collection(
        LineCollection(
            [o * um for o in view.scored_outlines],
            colors="k",
            linewidths=1.0,
            label="commanded path (scored segments)",
        )
    )
    axes.plot(
        view.raw_trace[:, 0] * um,
        view.raw_trace[:, 1] * um,
        ".",
        color="C3",
        ms=2.0,
        mew=0.0,
        alpha=0.15,
        label=f"raw samples, error x{view.magnification:g}",
    )
    trace = _broken_at_gaps(run, view.filtered_trace)
    axes.plot(trace[:, 0] * um, trace[:, 1] * um, "C3-", lw=1.1, label=view.legend)
    axes.set(
        xlabel="x (µm)",
        ylabel="y (µm)",
        title=f"{run.label}: commanded vs actual path",
        aspect="equal",
    )
    axes.set_xlim(low[0], high[0])
    axes.set_ylim(low[1], high[1])
    axes.ticklabel_format(useOffset=False)
    # Below the axes, in a band of the figure kept free: any path's data can fill any corner.
    legend = figure.legend(loc="lower center", fontsize=8, ncol=1)
    for handle in legend.legend_handles:  # the faint dots, legible in the legend
        handle.set_alpha(1.0)
        if hasattr(handle, "set_markersize"):
            handle.set_markersize(4.0)
    figure.tight_layout(rect=(0.0, legend_band / height, 1.0, 1.0))
    figure.savefig(out / names[0], dpi=120)
    plt.close(figure)

    span = _scored_span(run)
    t = series.t[span]
    filtered_error = np.full(run.scored.shape[0], np.nan)
    filtered_error[run.scored] = view.filtered_error
    figure, axes = plt.subplots(figsize=(8.0, 3.6))
    axes.plot(
        t,
        _scored_only(run, series.contour_error) * NM,
        "C0-",
        lw=0.8,
        label="exact ε (from /stage/position)",
    )
    controller = np.abs(_scored_only(run, series.controller_eps_n)) * NM
    if np.any(np.isfinite(controller)):
        axes.plot(
            t,
            controller,
            "C1-",
            lw=0.6,
            alpha=0.8,
            label="controller abs ε_n (/ccc/contour_error)",
        )
    axes.plot(
        t,
        filtered_error[span] * NM,
        "C3-",
        lw=1.0,
        label=f"ε of the filtered position ({view.window * 1e3:.3g} ms moving average)",
    )
    _finish_time_figure(
        figure, axes, run, "contour error (nm)", f"{run.label}: contour error", out / names[1]
    )

    figure, axes = plt.subplots(figsize=(8.0, 3.6))
    axial = series.axial_error
    axes.plot(t, _scored_only(run, axial[:, 0]) * NM, "C0-", lw=0.8, label="e_x = P_x - A_x")
    axes.plot(t, _scored_only(run, axial[:, 1]) * NM, "C3-", lw=0.8, label="e_y = P_y - A_y")
    _finish_time_figure(
        figure, axes, run, "axial error (nm)", f"{run.label}: axial errors", out / names[2]
    )

    planned = planned_speed(run)
    if planned is not None:
        reference_speed, _ = planned
        measured = np.full(run.scored.shape[0], np.nan)
        rows = np.flatnonzero(run.scored)
        measured[rows] = central_speed(
            series.t[rows],
            view.filtered,
            max(view.window_samples // 2, 1),
            groups=np.cumsum(np.diff(rows, prepend=rows[0]) > 1),  # runs of consecutive samples
        )
        names.append(f"{slug}_speed.png")
        figure, axes = plt.subplots(figsize=(8.0, 3.6))
        axes.plot(t, reference_speed * um, "k-", lw=1.0, label="planned |dP/dt|")
        axes.plot(
            t,
            measured[span] * um,
            "C3-",
            lw=0.8,
            label=f"measured speed (filtered position, {view.window * 1e3:.3g} ms difference)",
        )
        _finish_time_figure(
            figure, axes, run, "speed (µm/s)", f"{run.label}: speed along the path", out / names[3]
        )
    return names


def plot_convergence(run: Run, out: Path, slug: str) -> str:
    """Max and RMS contour error per trial of a repeated path (learning convergence)."""
    plt = _plot_module()
    trial = np.arange(len(run.trials))
    figure, axes = plt.subplots(figsize=(6.4, 3.6))
    axes.plot(trial, [m.contour_max * 1e9 for m in run.trials], "o-", label="max ε")
    axes.plot(trial, [m.contour_rms * 1e9 for m in run.trials], "s-", label="RMS ε")
    axes.set_xlabel("trial")
    axes.set_ylabel("contour error (nm)")
    axes.set_ylim(bottom=0.0)
    axes.set_title(f"{run.label}: contour error per trial")
    axes.grid(True, alpha=0.3)
    axes.legend()
    figure.tight_layout()
    name = f"{slug}_convergence.png"
    figure.savefig(out / name, dpi=120)
    plt.close(figure)
    return name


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
    xy_notes: dict[str, str] = {}
    for run, slug in zip(runs, _unique_slugs(runs)):
        view = xy_view(run, magnification)
        figures[slug] = plot_run(run, out, slug, magnification, view)
        if run.trials:
            figures[slug].append(plot_convergence(run, out, slug))
        xy_notes[slug] = xy_note(view)
        if export_csv:
            csv_files[slug] = f"{slug}.csv"
            write_csv(run, out / csv_files[slug])
    if len(runs) > 1:
        figures[""] = plot_comparison(runs, out)
    report = out / "report.md"
    write_markdown(runs, figures, csv_files, report, xy_notes)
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
    for run in runs:
        for warning in run.warnings:
            print(f"ccc_report: {warning}", file=sys.stderr)
    report = write_report(runs, args.out, export_csv=args.csv, magnification=args.magnify)
    print(summary_table(runs))
    print(f"report: {report}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
