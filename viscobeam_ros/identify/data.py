"""The data of an identification: one recorded run on a uniform grid, checked.

:func:`fit_data` turns a :class:`~viscobeam_ros.io.tables.RunTable` (a bag, an ``.mcap`` or a
CSV read by :func:`~viscobeam_ros.io.runs.read_run`) into a :class:`FitData`: the voltage
command held on each tick and the measured channels, refusing what cannot be fitted (no
command, no measured channel, stamps out of order or with gaps) with one line naming it.
Which columns mean what for each kind of run: docs/identification.md, "Data".
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import InvalidInputError
from ..io.tables import RunLogError, RunTable, read_table
from ..sim.sensors import MEASURED_COLUMNS

#: The channels an identification compares, in this order (hub angle, hub rate, tip
#: deflection, armature current).
CHANNELS = ("theta", "omega", "tip", "current")
#: Unit of each channel.
CHANNEL_UNITS = {"theta": "rad", "omega": "rad/s", "tip": "m", "current": "A"}
#: Column of each channel in a run table (the published measurements of a bag).
TABLE_COLUMNS = {"theta": "theta", "omega": "omega", "tip": "tip_deflection",
                 "current": "current"}
#: The columns a bag takes from the stamped ``joint_states`` (the others are placed by
#: receive time): what a re-sent measurement set repeats exactly.
STAMPED_COLUMNS = ("theta", "omega")
#: Column of each channel in a ``viscobeam simulate`` CSV (the sensors' samples).
SENSED_COLUMNS = dict(zip(CHANNELS, MEASURED_COLUMNS))
#: A step between two stamps longer than this many ticks is a gap (samples missing).
GAP_TICKS = 1.5
#: Largest relative spread of the steps between stamps that is still one uniform tick
#: (stamps in ns of a 1 kHz run are exact; a CSV's printed times round at 1e-16 s).
TICK_TOLERANCE = 1e-6
#: The command topic (relative name; a namespace may stand in front).
VOLTAGE_TOPIC = "motor/voltage"
#: The unstamped measurement topics of a bag by column, and the stamped tip's topic.
UNSTAMPED_TOPICS = {"current": "motor/current", "tip_deflection": "tip_deflection"}
TIP_POSITION_TOPIC = "tip/position"
#: Least share of command instants whose row after holds the command placed by order
#: (receive times misplace about 1 in 10 at load average 15): below, the bag lost commands
#: within the run and is placed by receive time.
MIN_ORDER_AGREEMENT = 0.7
#: Most commands missing at the start of a lock-step bag (its first 0.1 s at 1 kHz: those
#: sent before the recorder matched the exciter's writer, 24 measured at load average 12).
MAX_LOST_COMMANDS = 100
#: Sets minus commands of a lock-step bag that lost no command: every set answered, or all
#: but the last (the recording stopped before its answer).
COMPLETE_COUNTS = (0, 1)
#: The counts of missing commands :func:`_commands_lost` considers (-1: one more).
LOST_SEARCH = tuple(range(0, MAX_LOST_COMMANDS + 1)) + (-1,)
#: Fewest samples of a run that can be fitted.
MIN_SAMPLES = 10


class DataError(InvalidInputError):
    """A run that cannot be identified from (one line naming why)."""


@dataclass(frozen=True)
class FitData:
    """One run on the grid ``t_k = k dt``.

    Attributes
    ----------
    dt : float
        Tick, s.
    command : ndarray, shape (N,)
        Voltage command of each row, V: for a CSV the one held on ``[t_k, t_k + dt)``; for
        a bag with one command per ``period`` rows (a lock-step run, :attr:`period` set)
        the command that answered the set stamped ``t_k`` (in the order received), held
        over the ``period`` rows from there; for any other bag the last command received
        before the row's ``joint_states`` (``fit.acting_commands`` places both).
    applied : bool
        ``True`` if ``command`` already went through the amplifier (a ``viscobeam simulate``
        CSV: its ``voltage`` column is the voltage acting); ``False`` for a command as sent
        (a bag), which the fit passes through ``actuator.*`` (DAC, delay).
    channels : dict of str to ndarray
        Measured channels (keys of :data:`CHANNELS`), SI units, each shape (N,): sensor
        outputs (a bag's published measurements, the ``measured_*`` columns of a CSV), which
        the fit models through ``sensors.*``.
    source : str
        The run, for messages.
    period : int or None
        Rows per command of a lock-step bag (``None``: commands placed by receive time).
    """

    dt: float
    command: np.ndarray
    applied: bool
    channels: dict[str, np.ndarray]
    source: str
    period: int | None = None

    @property
    def samples(self) -> int:
        """Rows of the run."""
        return int(self.command.size)

    @property
    def duration(self) -> float:
        """``(N - 1) dt``, s."""
        return (self.samples - 1) * self.dt

    @property
    def t(self) -> np.ndarray:
        """The grid, s."""
        return np.arange(self.samples) * self.dt

    def head(self, samples: int) -> "FitData":
        """The first ``samples`` rows."""
        if samples >= self.samples:
            return self
        return FitData(self.dt, self.command[:samples], self.applied,
                       {c: v[:samples] for c, v in self.channels.items()}, self.source,
                       self.period)


def _sensed_csv_columns(path: Path) -> dict[str, np.ndarray] | None:
    """The ``measured_*`` columns of a ``viscobeam simulate`` CSV, or ``None`` if it has
    none."""
    header, data = read_table(path, "run file")
    if not all(name in header for name in SENSED_COLUMNS.values()):
        return None
    return {channel: data[:, header.index(name)] for channel, name in SENSED_COLUMNS.items()}


def tick_of(t: np.ndarray, source: str) -> float:
    """The uniform tick of the stamps ``t`` (s).

    Raises
    ------
    DataError
        For stamps out of order, repeated, or with gaps (a step longer than
        :data:`GAP_TICKS` ticks), naming the first place.
    """
    steps = np.diff(t)
    bad = np.flatnonzero(steps <= 0)
    if bad.size:
        k = int(bad[0])
        raise DataError(f"{source}: stamps out of order at sample {k + 1} (t = {t[k]:.9g} s "
                        f"then {t[k + 1]:.9g} s); identification needs increasing stamps")
    dt = float(np.median(steps))
    gaps = np.flatnonzero(steps > GAP_TICKS * dt)
    if gaps.size:
        k = int(gaps[0])
        missing = int(np.sum(np.round(steps[gaps] / dt) - 1))
        raise DataError(f"{source}: {missing} samples missing in the stamps (the first gap "
                        f"after t = {t[k]:.9g} s); identification needs every tick: record "
                        f"without loss, or cut the run before the gap")
    if float(np.max(np.abs(steps - dt))) > TICK_TOLERANCE * dt:
        k = int(np.argmax(np.abs(steps - dt)))
        raise DataError(f"{source}: the stamps are not on one uniform tick (step "
                        f"{steps[k]:.9g} s at t = {t[k]:.9g} s, typical {dt:.9g} s)")
    return dt


def _resent(run: RunTable) -> np.ndarray:
    """Per row of ``run``, whether it repeats the previous row's stamp and stamped values."""
    t = np.asarray(run.t, dtype=float)
    same = np.zeros(t.size, dtype=bool)
    same[1:] = t[1:] == t[:-1]
    for column in STAMPED_COLUMNS:
        if column in run.columns:
            values = np.asarray(run[column], dtype=float)
            equal = (values[1:] == values[:-1]) | (np.isnan(values[1:])
                                                   & np.isnan(values[:-1]))
            same[1:] &= equal
    return same


def _without_resent_sets(run: RunTable, same: np.ndarray | None = None) -> RunTable:
    """``run`` without the rows that repeat the previous row's stamp and its stamped
    measurements (:data:`STAMPED_COLUMNS`, from ``joint_states``): a lock-step simulator
    re-sends the set it waits with to a reader that joins (docs/simulator.md, "Lock-step"),
    and a recorder may hear both.  The unstamped channels are not compared: a bag places
    them by receive time, so the first copy of a set may hold the previous tick's current
    where a later copy holds its own (io/runs.py, :func:`~viscobeam_ros.io.runs.read_run`).
    ``same``: :func:`_resent` of ``run``, if known."""
    same = _resent(run) if same is None else same
    if not same.any():
        return run
    keep = ~same
    return RunTable({name: values[keep] for name, values in run.columns.items()},
                    run.source, run.kind, run.t0, run.topics, run.received, run.gaps,
                    run.notes + (f"{int(same.sum())} re-sent measurement sets left out",))


def _lockstep_commands(run: RunTable, rows: int) -> tuple[int, np.ndarray] | None:
    """The voltage commands of a lock-step bag in the order received, and the rows per
    command, or ``None`` for a bag that is not one (their count is no whole fraction of the
    rows, give or take the last).

    In lock-step each command answers one measurement set, in order (docs/simulator.md,
    "Lock-step"), so their order places them exactly where receive times, which another
    process's load reorders across topics, may not."""
    count = _topic_count(run, VOLTAGE_TOPIC)
    if count < 2:
        return None
    period = max(1, round(rows / count))
    if not -1 <= -(-rows // period) - count <= MAX_LOST_COMMANDS + 1:
        return None
    return period, _topic_values(run, [VOLTAGE_TOPIC])[VOLTAGE_TOPIC]


def _topic_name(run: RunTable, topic: str) -> str | None:
    """The bag's topic ``topic`` (a relative name; the least nested if namespaced)."""
    names = [n for n in run.topics if n.lstrip("/") == topic or n.endswith("/" + topic)]
    return min(names, key=lambda n: (n.count("/"), len(n))) if names else None


def _topic_count(run: RunTable, topic: str) -> int:
    """Messages of ``topic`` in the bag (0 without it)."""
    name = _topic_name(run, topic)
    return 0 if name is None else int(run.topics[name][1])


def _topic_values(run: RunTable, topics: list[str]) -> dict[str, np.ndarray]:
    """The ``std_msgs/Float64`` values of each of ``topics`` in the order recorded (one pass
    over the bag)."""
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    names = {_topic_name(run, topic): topic for topic in topics}
    values: dict[str, list[float]] = {topic: [] for topic in topics}
    with AnyReader([Path(run.source)], default_typestore=get_typestore(Stores.ROS2_JAZZY)) \
            as reader:
        conns = [c for c in reader.connections if c.topic in names]
        for conn, _, data in reader.messages(connections=conns):
            values[names[conn.topic]].append(
                float(reader.deserialize(data, conn.msgtype).data))
    return {topic: np.array(v) for topic, v in values.items()}


def _unstamped_in_order(run: RunTable) -> dict[str, np.ndarray]:
    """The unstamped measurement columns of a bag that can be placed by order: a topic with
    one message per row (per ``joint_states`` message, re-sent sets included), as a
    lock-step simulator publishes them, each tick and each re-send one of each, in order.
    Receive times place them only near their row: the recorder takes each topic on its
    own, and under load one lags the others by ticks.  The tip only without the stamped
    ``tip/position`` (which the bag reader pairs by stamp)."""
    wanted = {column: topic for column, topic in UNSTAMPED_TOPICS.items()
              if _topic_count(run, topic) == len(run)
              and not (column == "tip_deflection" and _topic_count(run, TIP_POSITION_TOPIC))}
    values = _topic_values(run, list(wanted.values())) if wanted else {}
    return {column: values[topic] for column, topic in wanted.items()}


def _commands_lost(values: np.ndarray, placed: np.ndarray, period: int) -> int | None:
    """How many commands of the start the recording lacks (-1: one more than the sets), of
    :data:`LOST_SEARCH`: the count that best matches the placement by receive time, where
    the row after a command instant holds (mostly) the answer to that instant's set.

    The exciter's or a controller's first command may reach the simulator before the
    recorder has matched its writer; the order of the rest is intact."""
    instants = np.arange(0, placed.size - 1, period)
    best, score = 0, -1
    for lost in LOST_SEARCH:
        index = instants // period - lost
        ok = (index >= 0) & (index < values.size)
        hits = int(np.sum(values[index[ok]] == placed[instants[ok] + 1]))
        if hits > score:
            best, score = lost, hits
    if score < MIN_ORDER_AGREEMENT * instants.size:
        return None         # commands lost within the run too: their order places nothing
    return best


def _lost_at_start(values: np.ndarray, placed: np.ndarray, period: int) -> int | None:
    """How many commands of the start the recording lacks: :func:`_commands_lost`, or 0
    when that finds no placement but the count is complete (a command for every set, but
    perhaps the last, not answered yet when the recording stopped).  Receive times agree
    with the order only "mostly": under load the recorder takes the command topic late, in
    bursts, and a PRBS of few levels matches by chance as often as not, so the agreement
    can fall below :data:`MIN_ORDER_AGREEMENT` where nothing was lost."""
    lost = _commands_lost(values, placed, period)
    if lost is None and -(-placed.size // period) - values.size in COMPLETE_COUNTS:
        return 0
    return lost


def fit_data(run: RunTable) -> FitData:
    """The :class:`FitData` of ``run``.

    A bag's ``voltage`` is the command as sent (``applied`` false), before the first one
    was received 0 V (nothing acts before); a CSV with the ``measured_*`` columns of
    ``viscobeam simulate`` gives its voltage as applied and those columns as the
    measurements; any other CSV (``viscobeam export``) is read as a bag.

    Raises
    ------
    DataError
        For a run without a voltage command or without a measured channel, fewer than
        :data:`MIN_SAMPLES` rows, stamps out of order or with gaps, a command missing after
        the first, or a measured channel with missing values.
    """
    source = str(run.source)
    if len(run) < MIN_SAMPLES:
        raise DataError(f"{source}: {len(run)} samples; identification needs at least "
                        f"{MIN_SAMPLES}")
    if not run.has("voltage"):
        raise DataError(f"{source}: no voltage command (topic motor/voltage or column "
                        f"voltage); identification re-simulates the commands as applied")
    in_order: dict[str, np.ndarray] = {}
    recorded = run  # a bag's rows as recorded, re-sent sets included
    if run.kind != "csv":
        resent = _resent(run)
        run = _without_resent_sets(run, resent)
    t = np.asarray(run.t, dtype=float)
    dt = tick_of(t, source)
    sensed_csv = None
    if run.kind == "csv":
        try:
            sensed_csv = _sensed_csv_columns(Path(run.source))
        except RunLogError as exc:
            raise DataError(str(exc)) from None
    command = np.asarray(run["voltage"], dtype=float).copy()
    first = int(np.flatnonzero(np.isfinite(command))[0])
    command[:first] = 0.0
    missing = np.flatnonzero(~np.isfinite(command))
    if missing.size:
        raise DataError(f"{source}: the voltage command is missing at t = "
                        f"{t[missing[0]]:.9g} s ({missing.size} samples) after the first "
                        f"one; identification needs the command of every tick")
    period = None
    if run.kind != "csv":
        ordered = _lockstep_commands(run, len(t))
        lost = None if ordered is None else _lost_at_start(ordered[1], command, ordered[0])
        if ordered is not None and lost is not None:
            period, values = ordered
            answers = -(-len(t) // period)
            # commands the recorder did not hear before its match: 0 V (one tick each);
            # one more than the sets (-1): the first set answered twice (the simulator
            # re-sent it, the sender heard both copies), the repeat left out; the last
            # rows' may act after the run (not answered yet): held
            values = np.concatenate([np.zeros(max(lost, 0)),
                                     values[max(-lost, 0):answers - lost]])
            values = np.concatenate([values, np.full(max(answers - values.size, 0),
                                                     values[-1])])
            command = np.repeat(values, period)[:len(t)]
            # lock-step: one message of each topic per set (elsewhere equal counts prove
            # nothing of the order)
            in_order = {column: series[~resent] for column, series in
                        _unstamped_in_order(recorded).items()}
    if sensed_csv is not None:
        raw = sensed_csv
    else:
        raw = {channel: np.asarray(in_order.get(column, run[column]), dtype=float)
               for channel, column in TABLE_COLUMNS.items() if column in run.columns}
    channels = {}
    for channel in CHANNELS:
        values = raw.get(channel)
        if values is None or not np.any(np.isfinite(values)):
            continue
        bad = np.flatnonzero(~np.isfinite(values))
        if bad.size:
            raise DataError(f"{source}: the measured {channel} is missing at t = "
                            f"{t[bad[0]]:.9g} s ({bad.size} samples); identification needs "
                            f"every sample of a channel it fits")
        channels[channel] = np.array(values, dtype=float)
    if not channels:
        raise DataError(f"{source}: no measured channel (hub angle, hub rate, tip "
                        f"deflection or current); identification compares them with the "
                        f"twin")
    return FitData(dt, command, sensed_csv is not None, channels, source, period)


def slowest_time(duration: float, periods: float, what: str, source: str) -> None:
    """Refuse a run of ``duration`` s shorter than ``periods`` s of the slowest fitted
    dynamics (``what`` names them)."""
    if not math.isfinite(periods) or duration < periods:
        raise DataError(f"{source}: {duration:.6g} s of data, too short for the slowest "
                        f"fitted dynamics ({what}): record at least {periods:.3g} s")
