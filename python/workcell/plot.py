"""workcell.plot: figures of logged fields over time (the command is `tools/workcell plot`,
workcell.cli.plot; docs/python_nodes.md).

One subplot per field, sharing the time axis; an array field is one line per element, labelled
`joint_position[0]` ...; the y axis carries the field's unit when its .lcm comment starts with one
(`// [rad] q`). Time is the messages' own `utime` (simulated time under emulation: the time the
data describes), in seconds since the channel's first message; `--time log` uses the logger's
receive time since the start of the log instead. The figure's default place is
`logs/<log name>_<channel>.png` at the top of the checkout.
"""
import re
import sys
from pathlib import Path

import numpy as np

from workcell import logfile
from workcell.bus import message_types
from workcell.paths import ROOT
from workcell.files import save_figure

LCM_SOURCE_DIR = ROOT / "lcmtypes"
DEFAULT_OUTPUT_DIR = ROOT / "logs"
MAX_LEGEND_ENTRIES = 12
FIGURE_WIDTH_IN = 9.0
SUBPLOT_HEIGHT_IN = 2.4
DPI = 120

_UNIT_COMMENT = re.compile(r"^\s*//\s*\[([^\]]+)\]")
_FIELD_LINE = re.compile(r"^\s*[A-Za-z_][\w.]*\s+([A-Za-z_]\w*)\s*(\[[^;]*\])?\s*;")


class PlotError(Exception):
    """The plot asked for cannot be made (no such field, a text field, ...)."""


# ---- units from the .lcm sources ---------------------------------------------------------------

def _units_of_type(type_name):
    """{field: unit} for fields whose comment block has a line starting with "[unit]"."""
    source = LCM_SOURCE_DIR / (type_name + ".lcm")
    units = {}
    if not source.is_file():
        return units
    block_unit = None  # the last "[unit]" line of the comment block just above
    for line in source.read_text().splitlines():
        if line.strip().startswith("//"):
            unit = _UNIT_COMMENT.match(line)
            block_unit = unit.group(1) if unit else block_unit
            continue
        field = _FIELD_LINE.match(line)
        if field and block_unit:
            units[field.group(1)] = block_unit
        block_unit = None
    return units


def field_unit(msg_cls, path):
    """The unit of a (dotted) field path, e.g. 'rad' for joint_position, or '' if unknown."""
    cls, unit = msg_cls, ""
    for part in path.split("."):
        name = part.split("[")[0]
        if cls is None or name not in cls.__slots__:
            return ""
        unit = _units_of_type(cls.__name__).get(name, "")
        typename = cls.__typenames__[cls.__slots__.index(name)]
        cls = message_types(PlotError).TYPES.get(typename.split(".")[-1]) if "." in typename else None
    return unit


# ---- the figure --------------------------------------------------------------------------------

def _numeric(channel, path):
    """(values, labels): a field as floats, (N,) or (N, k) with a label per column."""
    try:
        values = channel.field(path)
    except logfile.LogError as error:
        raise PlotError(str(error)) from None
    if values.dtype.kind not in "biuf":
        raise PlotError("%s of %s is %s, not numbers: it cannot be plotted"
                        % (path, channel.msg_cls.__name__,
                           "text" if values.dtype.kind in "US" else values.dtype))
    labels = logfile._column_labels(path, values.shape[1:])
    values = values.astype(float)
    if values.ndim > 2:
        values = values.reshape(len(values), -1)
    values[np.isinf(values)] = np.nan  # e.g. clearance +inf without obstacles: leave a gap
    return values, labels


def _time_axis(channel, time_base):
    """(seconds, label) for the x axis."""
    if time_base == "message" and "utime" in channel.msg_cls.__slots__:
        t = channel.message_times()
        if len(t) < 2 or (np.all(np.diff(t) >= 0) and t[-1] > t[0]):
            return t, "time [s] (message utime, from the first message)"
        print("note: %s carries no increasing utime; plotting against the logger's time"
              % channel.channel, file=sys.stderr)
    return channel.times, "time [s] (logged, from the start of the log)"


def make_figure(channel, fields, title=None, xlim=None, time_base="message"):
    """A matplotlib Figure of `fields` of a LogChannel over time, one subplot each."""
    import matplotlib
    matplotlib.use("Agg")  # no display: files only
    from matplotlib.figure import Figure

    if not fields:
        names = ", ".join(logfile.field_names(channel.msg_cls))
        raise PlotError("name at least one field; %s has: %s" % (channel.msg_cls.__name__, names))
    if len(channel) == 0:
        raise PlotError("%s has no decodable %s messages to plot"
                        % (channel.channel, channel.msg_cls.__name__))
    series = [(path,) + _numeric(channel, path) for path in fields]
    t, time_label = _time_axis(channel, time_base)
    figure = Figure(figsize=(FIGURE_WIDTH_IN, 0.8 + SUBPLOT_HEIGHT_IN * len(series)))
    axes = figure.subplots(len(series), 1, sharex=True, squeeze=False)[:, 0]
    for ax, (path, values, labels) in zip(axes, series):
        unit = field_unit(channel.msg_cls, path)
        if values.ndim == 1:
            ax.plot(t, values, linewidth=1.0, label=path)
        else:
            for column, label in enumerate(labels):
                ax.plot(t, values[:, column], linewidth=1.0, label=label)
            if len(labels) <= MAX_LEGEND_ENTRIES:
                ax.legend(loc="best", fontsize="small", ncol=min(len(labels), 3))
        ax.set_ylabel("%s [%s]" % (path, unit) if unit else path)
        ax.grid(True, linewidth=0.4, alpha=0.6)
    axes[-1].set_xlabel(time_label)
    if xlim is not None:
        axes[-1].set_xlim(*xlim)
    figure.suptitle(title or "%s: %s (%s)" % (Path(channel.path).name, channel.channel,
                                              channel.msg_cls.__name__))
    figure.tight_layout()
    return figure


def plot_channel(channel, fields, output, title=None, xlim=None, time_base="message"):
    """Draw `fields` of a LogChannel over time into the PNG `output`; returns its path."""
    figure = make_figure(channel, fields, title, xlim, time_base)
    Path(output).parent.mkdir(parents=True, exist_ok=True)
    save_figure(figure, output, dpi=DPI)
    return output


def default_output(log_path, channel):
    return DEFAULT_OUTPUT_DIR / ("%s_%s.png" % (Path(log_path).stem, channel))
