"""Block diagrams drawn from an interconnect's own connection data (Fig. 2)."""

from __future__ import annotations

from collections import defaultdict

import numpy as np
from matplotlib.figure import Figure

__all__ = ["block_edges", "plot_block_diagram"]


def _owner(offsets, sizes, index):
    for k, (start, size) in enumerate(zip(offsets, sizes, strict=True)):
        if start <= index < start + size:
            return k
    raise IndexError(index)


def block_edges(sys):
    """The signals between the blocks of an interconnect, read from ``connect_map``.

    Parameters
    ----------
    sys : control.InterconnectedSystem
        Any interconnect (for example from :func:`~pmctl.closed_loop`).

    Returns
    -------
    dict
        ``{(source, destination): [signal, ...]}`` with block names; external
        inputs of ``sys`` appear with source ``"<input>"``. A connection with
        a gain other than 1 is labelled ``"gain*signal"``.

    Examples
    --------
    >>> from pmctl import closed_loop
    >>> edges = block_edges(closed_loop("pbcndo"))
    >>> edges[("ndo", "pbc")], edges[("plant", "friction")]
    (['d_hat'], ['v'])
    """
    if not hasattr(sys, "connect_map"):
        raise ValueError(f"{sys.name!r} is not an interconnect; there is nothing to draw")
    blocks = sys.syslist
    in_sizes = [b.ninputs for b in blocks]
    out_sizes = [b.noutputs for b in blocks]
    edges = defaultdict(list)
    for i, j in zip(*np.nonzero(sys.connect_map), strict=True):
        src = blocks[_owner(sys.output_offset, out_sizes, j)]
        dst = blocks[_owner(sys.input_offset, in_sizes, i)]
        label = src.output_labels[j - sys.output_offset[blocks.index(src)]]
        gain = sys.connect_map[i, j]
        edges[(src.name, dst.name)].append(label if gain == 1 else f"{gain:g}*{label}")
    for i, k in zip(*np.nonzero(sys.input_map), strict=True):
        dst = blocks[_owner(sys.input_offset, in_sizes, i)]
        edges[("<input>", dst.name)].append(sys.input_labels[k])
    return dict(edges)


def _layers(names, edges):
    """Column of each block: longest path from the sources, ignoring feedback edges."""
    succ = defaultdict(list)
    for src, dst in edges:
        succ[src].append(dst)
    has_input = {dst for _, dst in edges}
    order = [n for n in names if n not in has_input] + [n for n in names if n in has_input]
    state, back = {}, set()

    def visit(node):
        state[node] = "open"
        for nxt in succ[node]:
            if state.get(nxt) == "open":
                back.add((node, nxt))
            elif nxt not in state:
                visit(nxt)
        state[node] = "done"

    for node in order:
        if node not in state:
            visit(node)
    column = dict.fromkeys(names, 0)
    for _ in names:                       # longest path over the acyclic part
        for src, dst in edges:
            if (src, dst) not in back and src in column:
                column[dst] = max(column[dst], column[src] + 1)
    return column, back


#: Figure 2's arrangement for the roles of pmctl blocks, as (column, row).
_ROLE_PLACES = {"reference": (0.0, 0.0), "controller": (1.0, 0.0), "plant": (2.0, 0.0),
                "disturbance": (2.5, 1.0), "observer": (1.5, -1.0), "signal": (3.0, -1.0)}


def _role_positions(sys, names):
    """Figure 2's layout when every block is a pmctl block with a distinct role."""
    roles = [getattr(getattr(b, "pmctl_block", None), "role", None) for b in sys.syslist]
    if "<input>" in names:
        roles.append("input")
    if len(set(roles)) != len(roles) or not set(roles) <= {*_ROLE_PLACES, "input"}:
        return None
    places = {**_ROLE_PLACES, "input": (0.0, -1.0)}
    order = [b.name for b in sys.syslist] + (["<input>"] if "<input>" in names else [])
    return {name: (3.2 * places[role][0], 1.8 * places[role][1])
            for name, role in zip(order, roles, strict=True)}


def _layered_positions(names, edges, column):
    rows = defaultdict(list)
    for name in names:
        rows[column[name]].append(name)
    pos = {}
    for col in sorted(rows):
        # order a column by the mean row of the blocks feeding it (fewer crossings)
        def feeding_row(name):
            ys = [pos[src][1] for src, dst in edges if dst == name and src in pos]
            return -float(np.mean(ys)) if ys else 0.0

        members = sorted(rows[col], key=feeding_row)
        for k, name in enumerate(members):
            pos[name] = (3.2 * col, -1.8 * (k - (len(members) - 1) / 2))
    return pos


def plot_block_diagram(sys, *, ax=None, title=None):
    """Draw the blocks of an interconnect and the named signals between them.

    Parameters
    ----------
    sys : control.InterconnectedSystem
        Any interconnect; nothing is drawn from a fixed picture.
    ax : matplotlib.axes.Axes, optional
        Axes to draw on; default a new figure.
    title : str, optional
        Axes title; default the system name.

    Returns
    -------
    matplotlib.figure.Figure
        The figure drawn on.

    Notes
    -----
    Only the connections are read from ``sys`` (``connect_map`` and
    ``input_map``). A loop of pmctl blocks with one block per role is laid
    out as the paper's Figure 2; any other interconnect is laid out in
    columns by the longest signal path from its sources. Feedback
    connections (those closing a cycle) are drawn as arcs.

    Examples
    --------
    >>> from pmctl import closed_loop, plot_block_diagram
    >>> fig = plot_block_diagram(closed_loop("pbcndo"))
    >>> shown = {t.get_text() for t in fig.axes[0].texts}
    >>> {"plant", "pbc", "ndo", "friction", "d_hat", "v, x"} <= shown
    True
    """
    edges = block_edges(sys)
    names = [b.name for b in sys.syslist]
    if any(src == "<input>" for src, _ in edges):
        names = ["<input>", *names]
    column, back = _layers(names, edges)
    pos = _role_positions(sys, names) or _layered_positions(names, edges, column)
    xs = [p[0] for p in pos.values()]
    ys = [p[1] for p in pos.values()]
    if ax is None:
        fig = Figure(figsize=(0.85 * (max(xs) - min(xs) + 3.2), 0.85 * (max(ys) - min(ys) + 3.6)),
                     layout="constrained")
        ax = fig.add_subplot()
    fig = ax.figure
    ax.set_aspect("equal")      # arcs bend in display space: keep it equal to data space
    box = {"boxstyle": "round,pad=0.5", "facecolor": "#e8f0fa", "edgecolor": "#2b5d9b"}
    for name, (x, y) in pos.items():
        style = dict(box, facecolor="white", linestyle="--") if name == "<input>" else box
        ax.text(x, y, "input" if name == "<input>" else name, ha="center", va="center",
                fontsize=11, bbox=style, zorder=3)
    for (src, dst), labels in sorted(edges.items()):
        (x0, y0), (x1, y1) = pos[src], pos[dst]
        span = abs(x1 - x0) / 3.2
        if (dst, src) in edges:
            rad = 0.25                      # a pair of opposite arrows: bend both apart
        elif (src, dst) in back:
            rad = 0.4
        else:
            rad = 0.35 if span > 1.5 else 0.0   # long edges bend below the row
        ax.annotate("", xy=(x1, y1), xytext=(x0, y0),
                    arrowprops={"arrowstyle": "-|>", "color": "#444444", "shrinkA": 22,
                                "shrinkB": 22, "connectionstyle": f"arc3,rad={rad}"})
        mx, my = (x0 + x1) / 2, (y0 + y1) / 2
        # the label sits on the arc: offset the midpoint perpendicular to the chord
        nx, ny = (y1 - y0), -(x1 - x0)
        mx, my = mx + rad * nx / 2, my + rad * ny / 2
        ax.text(mx, my, ", ".join(sorted(labels)), ha="center", va="center", fontsize=8,
                color="#8a2b0e", bbox={"facecolor": "white", "edgecolor": "none", "pad": 1},
                zorder=4)
    ax.set_xlim(min(xs) - 1.6, max(xs) + 1.6)
    ax.set_ylim(min(ys) - 1.8, max(ys) + 1.8)
    ax.set_axis_off()
    ax.set_title(sys.name if title is None else title)
    return fig
