"""Reading shared-space recordings from CSV, with errors that name the file, line and column.

The schema (one row per agent per frame, header required, any column order)::

    frame_id   int     frame number, increasing with time
    agent_id   int     agent identifier, unique within a scene
    pos_x      float   metres
    pos_y      float   metres
    label      str     agent class label, e.g. ped / car / bike (see ``label_map``)
    timestamp  float   seconds, on a uniform grid t0 + k * dt (within RATE_TOLERANCE * dt, 1 %)
    vel_x      float   optional, m/s: checked to be numbers, never used (see below)
    vel_y      float   optional, m/s
    scene_id   str     optional, several scenes give several recordings

Velocities are always derived from the positions by the causal rule of
:func:`~predictor.data.backward_velocities`: ``v[t] = (p[t] - p[t-1]) / dt`` where the agent is
present at ``t`` and ``t-1``, and 0 (unknown, :attr:`Recording.velocity_known` False) at the first
frame of each presence run. Velocity columns in a file are not trusted: HBS's own columns copy the
second frame's value into the first, a forward difference that reads the future.

The clock: ``dt`` and ``t0`` are fitted by least squares to the frames' timestamps (see
:func:`~predictor.data.rate.fit_uniform_grid`); missing frames leave empty slots.
"""

from __future__ import annotations

import csv
import difflib
import os
from pathlib import Path
from typing import Mapping

import numpy as np

from .exceptions import DataError
from .rate import RATE_TOLERANCE, fit_uniform_grid
from .recording import AgentClass, Recording, backward_velocities

REQUIRED_COLUMNS = ("frame_id", "agent_id", "pos_x", "pos_y", "label", "timestamp")
OPTIONAL_COLUMNS = ("vel_x", "vel_y", "scene_id")

DEFAULT_LABEL_MAP: dict[str, AgentClass] = {
    "ped": AgentClass.PEDESTRIAN,
    "pedestrian": AgentClass.PEDESTRIAN,
    "car": AgentClass.VEHICLE,
    "veh": AgentClass.VEHICLE,
    "vehicle": AgentClass.VEHICLE,
    "bike": AgentClass.CYCLIST,
    "cyclist": AgentClass.CYCLIST,
}


def read_scenes(
    path: str | os.PathLike,
    label_map: Mapping[str, AgentClass | str] | None = None,
    *,
    source: str | None = None,
) -> list[Recording]:
    """Read every scene of a CSV file in the documented schema.

    Args:
        path: the CSV file.
        label_map: label -> class (name or :class:`AgentClass`); merged over
            :data:`DEFAULT_LABEL_MAP`, so only extra labels need to be given.
        source: name stored in each recording (default: the path).

    Returns:
        One :class:`Recording` per ``scene_id`` (a file without that column is one scene),
        in order of first appearance.

    Raises:
        DataError: naming the file, the 1-based line and the column, for any malformed input.
    """
    path = Path(path)
    if not path.is_file():
        raise DataError(path, "no such file")
    mapping = dict(DEFAULT_LABEL_MAP)
    for k, v in (label_map or {}).items():
        mapping[str(k).strip().lower()] = AgentClass.parse(v)

    with open(path, newline="", encoding="utf-8") as fh:
        reader = csv.reader(fh)
        header = next(reader, None)
        while header is not None and not any(h.strip() for h in header):
            header = next(reader, None)
        if header is None:
            raise DataError(path,
                            "the file is empty; expected a header line with columns " + ", ".join(REQUIRED_COLUMNS))
        header_line = reader.line_num
        names = [h.strip().lower() for h in header]
        cols = {n: i for i, n in enumerate(names)}
        for req in REQUIRED_COLUMNS:
            if req not in cols:
                near = difflib.get_close_matches(req, names, n=1)
                hint = f" (found '{near[0]}': misspelled?)" if near else ""
                raise DataError(
                    path,
                    f"missing required column '{req}'{hint}; the header has: {', '.join(names)}",
                    line=header_line,
                )
        if ("vel_x" in cols) != ("vel_y" in cols):
            have, missing = ("vel_x", "vel_y") if "vel_x" in cols else ("vel_y", "vel_x")
            raise DataError(path, f"column '{have}' is given without '{missing}'", line=header_line)
        rows: list[list[str]] = []
        lines: list[int] = []
        width = len(names)
        for row in reader:
            if not row or not any(c.strip() for c in row):
                continue
            if len(row) != width:
                raise DataError(path, f"expected {width} fields, found {len(row)}", line=reader.line_num)
            rows.append(row)
            lines.append(reader.line_num)
    if not rows:
        raise DataError(path, "the file has a header but no data rows")

    table = np.array(rows, dtype=object)
    line_no = np.asarray(lines, dtype=np.int64)

    def column(name: str) -> np.ndarray:
        return table[:, cols[name]]

    frame = _integers(path, column("frame_id"), line_no, "frame_id")
    agent = _integers(path, column("agent_id"), line_no, "agent_id")
    px = _floats(path, column("pos_x"), line_no, "pos_x")
    py = _floats(path, column("pos_y"), line_no, "pos_y")
    ts = _floats(path, column("timestamp"), line_no, "timestamp")
    has_vel = "vel_x" in cols
    if has_vel:  # checked to be numbers, not used: velocities come from positions (module docstring)
        _floats(path, column("vel_x"), line_no, "vel_x")
        _floats(path, column("vel_y"), line_no, "vel_y")
    labels = np.array([s.strip().lower() for s in column("label")], dtype=object)
    scenes = np.array([s.strip() for s in column("scene_id")], dtype=object) if "scene_id" in cols else None

    unknown = ~np.isin(labels, list(mapping))
    if unknown.any():
        i = int(np.argmax(unknown))
        raise DataError(
            path,
            f"unknown label {labels[i]!r}; known labels: {', '.join(sorted(mapping))} "
            "(pass label_map={label: 'pedestrian' | 'vehicle' | 'cyclist'} for others)",
            line=int(line_no[i]),
            column="label",
        )

    if scenes is None:
        groups = [("0", np.arange(len(rows)))]
    else:
        uniq, first = np.unique(scenes, return_index=True)
        groups = [(str(s), np.nonzero(scenes == s)[0]) for s in uniq[np.argsort(first)]]

    name = source or str(path)
    out = []
    for scene, idx in groups:
        out.append(
            _build(
                path, name, scene, frame[idx], agent[idx], px[idx], py[idx], ts[idx], labels[idx], line_no[idx],
                mapping,
            )
        )
    return out


def load_csv(
    path: str | os.PathLike,
    label_map: Mapping[str, AgentClass | str] | None = None,
    *,
    scene_id: str | None = None,
    source: str | None = None,
) -> Recording:
    """Read one scene of a CSV file (see :func:`read_scenes` for the schema and errors).

    Args:
        scene_id: which scene to return when the file holds several (required then).
    """
    scenes = read_scenes(path, label_map, source=source)
    if scene_id is None:
        if len(scenes) > 1:
            ids = ", ".join(r.scene_id for r in scenes)
            raise DataError(path, f"the file holds {len(scenes)} scenes ({ids}); pass scene_id= or use read_scenes()")
        return scenes[0]
    for rec in scenes:
        if rec.scene_id == str(scene_id):
            return rec
    raise DataError(path, f"no scene {scene_id!r}; scenes: {', '.join(r.scene_id for r in scenes)}", column="scene_id")


# ---------------------------------------------------------------------------- helpers
def _floats(path, values: np.ndarray, line_no: np.ndarray, name: str) -> np.ndarray:
    try:
        arr = np.array(values, dtype=np.float64)
    except ValueError:
        arr = None
    if arr is None:
        for v, ln in zip(values, line_no, strict=True):
            try:
                float(v)
            except ValueError:
                raise DataError(path, f"expected a number, found {v.strip()!r}", line=int(ln), column=name) from None
    bad = ~np.isfinite(arr)
    if bad.any():
        i = int(np.argmax(bad))
        raise DataError(path, f"expected a finite number, found {str(values[i]).strip()!r}", line=int(line_no[i]),
                        column=name)
    return arr


def _integers(path, values: np.ndarray, line_no: np.ndarray, name: str) -> np.ndarray:
    arr = _floats(path, values, line_no, name)
    frac = arr != np.round(arr)
    if frac.any():
        i = int(np.argmax(frac))
        raise DataError(path, f"expected an integer, found {str(values[i]).strip()!r}", line=int(line_no[i]),
                        column=name)
    return arr.astype(np.int64)


def _build(path, name, scene, frame, agent, px, py, ts, labels, line_no, mapping) -> Recording:
    # (frame, agent) must be unique
    order = np.lexsort((agent, frame))
    f_s, a_s = frame[order], agent[order]
    dup = np.nonzero((f_s[1:] == f_s[:-1]) & (a_s[1:] == a_s[:-1]))[0]
    if dup.size:
        i, j = order[dup[0]], order[dup[0] + 1]
        first, second = sorted((int(line_no[i]), int(line_no[j])))
        raise DataError(
            path, f"duplicate row for frame {frame[i]}, agent {agent[i]} (first at line {first})", line=second,
            column="agent_id"
        )

    # one label per agent
    ids, inv = np.unique(agent, return_inverse=True)
    by_agent = np.lexsort((line_no, inv))
    inv_s, lab_s = inv[by_agent], labels[by_agent]
    clash = np.nonzero((inv_s[1:] == inv_s[:-1]) & (lab_s[1:] != lab_s[:-1]))[0]
    if clash.size:
        k = by_agent[clash[0] + 1]
        raise DataError(
            path,
            f"agent {agent[k]} has two labels, {lab_s[clash[0]]!r} and {labels[k]!r}",
            line=int(line_no[k]),
            column="label",
        )
    first_row = by_agent[np.r_[0, np.nonzero(inv_s[1:] != inv_s[:-1])[0] + 1]]
    agent_labels = labels[first_row]

    # one timestamp per frame, strictly increasing with frame id, on a uniform grid
    frames, finv = np.unique(frame, return_inverse=True)
    f_order = np.lexsort((line_no, finv))
    fi_s, ts_s = finv[f_order], ts[f_order]
    mismatch = np.nonzero((fi_s[1:] == fi_s[:-1]) & (ts_s[1:] != ts_s[:-1]))[0]
    if mismatch.size:
        k = f_order[mismatch[0] + 1]
        raise DataError(
            path,
            f"frame {frame[k]} has two timestamps, {ts_s[mismatch[0]]!r} and {ts[k]!r}",
            line=int(line_no[k]),
            column="timestamp",
        )
    frame_first = f_order[np.r_[0, np.nonzero(fi_s[1:] != fi_s[:-1])[0] + 1]]
    frame_t = ts[frame_first]
    if len(frames) > 1:
        steps = np.diff(frame_t)
        if (steps <= 0).any():
            k = int(np.argmax(steps <= 0))
            row = frame_first[k + 1]
            raise DataError(
                path,
                f"timestamp {frame_t[k + 1]:g} at frame {frames[k + 1]} is not after {frame_t[k]:g} "
                f"at frame {frames[k]} "
                f"(dt must be positive; rows must have timestamps increasing with frame_id)",
                line=int(line_no[row]),
                column="timestamp",
            )
        grid = fit_uniform_grid(frame_t)
        if not grid.uniform:
            k = grid.worst(frame_t)
            raise DataError(
                path,
                f"timestamp {frame_t[k]:g} at frame {frames[k]} is {grid.deviation[k]:.0%} of a frame off the "
                "uniform grid "
                f"{grid.t0:g} + k * {grid.dt:.6g} s fitted to the file (at most {RATE_TOLERANCE:.0%} allowed); "
                "resample the recording onto a uniform clock",
                line=int(line_no[frame_first[k]]),
                column="timestamp",
            )
        slot_of_frame, dt, t_start = grid.slots, grid.dt, grid.t0
    else:
        dt = 1.0
        slot_of_frame = np.zeros(1, dtype=np.int64)
        t_start = float(frame_t[0])

    T = int(slot_of_frame[-1]) + 1
    N = len(ids)
    slot = slot_of_frame[finv]
    positions = np.zeros((T, N, 2))
    present = np.zeros((T, N), dtype=bool)
    positions[slot, inv, 0] = px
    positions[slot, inv, 1] = py
    present[slot, inv] = True
    # velocity columns were validated as numbers; velocities always come from positions (causal)
    velocities = backward_velocities(positions, present, dt)
    frame_ids = np.full(T, -1, dtype=np.int64)
    frame_ids[slot_of_frame] = frames
    classes = np.array([int(mapping[lab]) for lab in agent_labels], dtype=np.int8)
    return Recording(
        times=t_start + dt * np.arange(T),
        frame_ids=frame_ids,
        agent_ids=ids.astype(np.int64),
        agent_class=classes,
        labels=agent_labels.astype(object),
        positions=positions,
        velocities=velocities,
        present=present,
        source=name,
        scene_id=scene,
        _dt=dt,
    )
