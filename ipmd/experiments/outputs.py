"""Deterministic figure and table output for the notebooks.

Figures go to the directory named by the environment variable ``IPMD_FIGURES_DIR`` (``ipmd
figures`` sets it), as PDF and PNG without timestamps or version strings, so the same numbers give
the same bytes. The numbers behind each figure go next to it as CSV, and beside every CSV
``<name>.settings.json`` records what produced it: the notebook's setting (fast or full), the
settings it registered with :func:`record_settings` and the sweep specs it ran or read (which
:func:`ipmd.experiments.notebook_sweep` and ``committed_sweep`` register). A notebook run by hand
(JupyterLab, ``jupytext --execute``) writes into ``build/figures/`` of the repository, never into
the committed ``paper_figures/`` unless ``IPMD_FIGURES_DIR`` says so.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import TYPE_CHECKING, Any, cast

import matplotlib
import numpy as np
import pandas as pd
from matplotlib import colors as mcolors

from .._core.io import atomic_path, atomic_write_text, json_plain
from .._core.paths import repository_root, scratch

if TYPE_CHECKING:
    from matplotlib.artist import Artist
    from matplotlib.axes import Axes
    from matplotlib.collections import Collection
    from matplotlib.figure import Figure
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch

__all__ = ["figures_dir", "fast", "save_figure", "save_table", "record_settings", "record_sweep", "check_figure",
           "check_certificates", "check_sweep_certificates", "series_styles", "PALETTE", "LINESTYLES"]


def figures_dir() -> Path:
    """Where figures are written: ``$IPMD_FIGURES_DIR`` (a relative path is taken from the
    repository root, not from the working directory), else ``<root>/build/figures`` (or
    ``build/figures-fast`` with ``IPMD_FAST``), else, outside a clone, ``./ipmd-figures``."""
    root = repository_root()
    configured = os.environ.get("IPMD_FIGURES_DIR")
    if configured:
        path = Path(configured)
        if not path.is_absolute() and root is not None:
            path = root / path
    elif root is not None:
        path = scratch("figures-fast" if fast() else "figures")
    else:
        path = Path.cwd() / "ipmd-figures"
    path.mkdir(parents=True, exist_ok=True)
    return path


def fast() -> bool:
    """True when ``IPMD_FAST`` is set: notebooks then run a small setting (for ``make test``)."""
    return os.environ.get("IPMD_FAST", "") not in ("", "0")


def _record(path: Path) -> None:
    """Note an output in ``$IPMD_OUTPUT_MANIFEST`` (set by ``ipmd figures``), whose stamp then
    vouches for the file's hash."""
    manifest = os.environ.get("IPMD_OUTPUT_MANIFEST")
    if manifest:
        with open(manifest, "a") as stream:
            stream.write(f"{path.name}\n")


def save_figure(fig: Figure, name: str) -> list[Path]:
    """Write ``name.pdf`` and ``name.png``, byte-for-byte reproducible, each atomically.

    The figure must stand alone: :func:`check_figure` runs first, and a figure it rejects is not
    written (ValueError naming the figure, the axes and the series)."""
    check_figure(fig, name=name)
    matplotlib.rcParams["svg.hashsalt"] = "ipmd"
    out = figures_dir()
    paths = [out / f"{name}.pdf", out / f"{name}.png"]
    with atomic_path(paths[0]) as temporary:
        fig.savefig(temporary, bbox_inches="tight",
                    metadata={"CreationDate": None, "ModDate": None, "Producer": None, "Creator": None})
    with atomic_path(paths[1]) as temporary:
        fig.savefig(temporary, bbox_inches="tight", dpi=150, metadata={"Software": None})
    for path in paths:
        _record(path)
    return paths


#: What this process' notebook registered so far (:func:`record_settings`).
_SETTINGS: dict = {}


def record_settings(**settings: Any) -> None:
    """Register settings behind the tables this notebook writes next (iterations, γ, step, …):
    :func:`save_table` writes them beside each CSV. Values must be JSON-serialisable (numpy
    scalars are converted); a key registered again is replaced. ``sweeps`` is reserved for the
    sweep specs, which the sweep helpers register by name."""
    if "sweeps" in settings:
        raise ValueError("record_settings: 'sweeps' is reserved for the sweep specs the notebook runs")
    try:
        _SETTINGS.update(json.loads(json.dumps(settings, default=json_plain)))
    except TypeError as error:
        raise TypeError(f"record_settings: {error}") from None


def record_sweep(name: str, spec: dict) -> None:
    """Register the spec of sweep ``name`` that the notebook ran or read (beside its tables)."""
    _SETTINGS.setdefault("sweeps", {})[name] = json.loads(json.dumps(spec, default=json_plain))


def save_table(frame: pd.DataFrame, name: str) -> Path:
    """Write ``name.csv`` with 12 significant digits and ``name.settings.json`` beside it (the
    settings registered so far, see :func:`record_settings`), each atomically."""
    out = figures_dir()
    path = out / f"{name}.csv"
    with atomic_path(path) as temporary:
        frame.to_csv(temporary, index=False, float_format="%.12g")
    _record(path)
    sidecar = out / f"{name}.settings.json"
    record = {"table": path.name, "setting": "fast" if fast() else "full", **_SETTINGS}
    atomic_write_text(sidecar, json.dumps(record, indent=1, sort_keys=True, ensure_ascii=False) + "\n")
    _record(sidecar)
    return path


# --- certificates along runs -------------------------------------------------------------------

#: How far, relative to max(1, |f*|), an error may lie below 0 or above its certificate before
#: :func:`check_certificates` fails: the exact evaluations agree with each other to about 10⁻¹⁵
#: relative (10⁻¹¹ with an iterative linear solver at γ = 0.99), so 10⁻⁹ is rounding, not slack.
CERTIFICATE_SLACK = 1e-9


def check_certificates(label: str, error: Any, certificate: Any, *, optimum: Any) -> dict[str, Any]:
    """Check 0 ≤ error ≤ certificate at every recorded iterate, and summarise certificate/error.

    The reach certificate C(π) ≥ f(π*) − f(π) is proven (``docs/theory.md``, C1–C8): a run that
    records it (``certify=True``, or a sweep with ``certify = true``) can be checked against the
    true error at every iterate, and a failure is a failed proof or a bug, never chance.

    Parameters
    ----------
    label : str
        What the iterates are (a run, a sweep), for the message and the summary.
    error, certificate : array_like, (n,)
        f(π*) − f(π_k) and C(π_k) at the same n ≥ 1 recorded iterates (of one run or of many).
    optimum : float or array_like, (n,)
        f(π*) of each iterate's problem: the rounding allowance is ``CERTIFICATE_SLACK`` ·
        max(1, |f*|).

    Returns
    -------
    dict
        One row for a table: ``run``, ``iterates``, the largest error and the smallest
        certificate, and the smallest, median and largest certificate/error
        over the iterates whose error exceeds the allowance (NaN if there are none: then the
        ratio says nothing), with their number ``ratios over``.

    Raises
    ------
    ValueError
        If the arrays are empty, of different lengths or not finite.
    AssertionError
        If an error is below 0 or above its certificate by more than the allowance: the message
        names ``label`` and the first such iterate.
    """
    error = np.asarray(error, dtype=np.float64).ravel()
    certificate = np.asarray(certificate, dtype=np.float64).ravel()
    if error.size == 0 or certificate.shape != error.shape:
        raise ValueError(f"check_certificates: error and certificate must be {max(error.size, 1)} values each "
                         f"for {label!r}, got {error.size} and {certificate.size}")
    scale = np.maximum(1.0, np.abs(np.broadcast_to(np.asarray(optimum, dtype=np.float64), error.shape)))
    if not (np.isfinite(error).all() and np.isfinite(certificate).all() and np.isfinite(scale).all()):
        raise ValueError(f"check_certificates: error, certificate and optimum of {label!r} must be finite")
    allowance = CERTIFICATE_SLACK * scale
    for failed, what in ((error < -allowance, "an error below 0 (an iterate beats π*)"),
                         (error > certificate + allowance, "an error above its certificate")):
        if failed.any():
            first = int(np.argmax(failed))
            raise AssertionError(f"{label}: {what} at recorded iterate {first}: error {error[first]!r}, "
                                 f"certificate {certificate[first]!r}")
    informative = error > allowance
    ratio = certificate[informative] / error[informative]
    summary = (float(ratio.min()), float(np.median(ratio)), float(ratio.max())) if ratio.size else (np.nan,) * 3
    return {"run": label, "iterates": int(error.size), "largest error": float(error.max()),
            "smallest certificate": float(certificate.min()), "ratios over": int(ratio.size),
            "smallest certificate / error": summary[0], "median certificate / error": summary[1],
            "largest certificate / error": summary[2]}


def check_sweep_certificates(label: str, results: pd.DataFrame, runs: pd.DataFrame) -> dict[str, Any]:
    """:func:`check_certificates` over every recorded iterate of a sweep run with ``certify = true``.

    Parameters
    ----------
    label : str
        The sweep, for the message and the summary.
    results, runs : pandas.DataFrame
        The sweep's tables (:func:`ipmd.experiments.sweep`, ``notebook_sweep``): ``results`` with
        the columns ``run``, ``error`` and ``certificate``, ``runs`` with ``run`` and ``optimum``.

    Returns
    -------
    dict
        The row of :func:`check_certificates` over the runs that recorded certificates, with their
        number ``runs`` and the number of ``runs without certificates`` (a mixed sweep's methods
        that record none, such as adaptive PMD).

    Raises
    ------
    ValueError
        If ``results`` has no ``certificate`` column (the sweep did not certify), no run recorded
        one, or ``results`` names a run that ``runs`` does not hold.
    """
    if "certificate" not in results.columns:
        raise ValueError(f"check_sweep_certificates: the results of {label!r} have no certificate column; "
                         f"run the sweep with certify = true in its [solver] section")
    optimum = results["run"].map(runs.set_index("run")["optimum"])
    if optimum.isna().any():
        raise ValueError(f"check_sweep_certificates: results of {label!r} name runs that runs does not hold")
    # the runs of methods that record no certificate (a mixed sweep's baselines) have none at all;
    # a certified run with a missing value is refused by check_certificates
    certified = results["certificate"].notna().groupby(results["run"]).transform("any").to_numpy(dtype=bool)
    if not certified.any():
        raise ValueError(f"check_sweep_certificates: no run of {label!r} recorded a certificate")
    row = check_certificates(label, results["error"][certified], results["certificate"][certified],
                             optimum=optimum[certified])
    return {"run": row.pop("run"), "runs": int(results["run"][certified].nunique()),
            "runs without certificates": int(results["run"][~certified].nunique()), **row}


# --- figures that stand alone -------------------------------------------------------------------

#: The Okabe–Ito colour-blind-safe palette, yellow last (faint on white): M. Okabe and K. Ito,
#: *Color Universal Design (CUD): how to make figures and presentations that are friendly to
#: colorblind people* (2008, https://jfly.uni-koeln.de/color/), as recommended by B. Wong, "Points
#: of view: Color blindness", *Nature Methods* 8, 441 (2011). Blue, vermillion, bluish green,
#: reddish purple, orange, sky blue, black, yellow.
PALETTE = ("#0072B2", "#D55E00", "#009E73", "#CC79A7", "#E69F00", "#56B4E9", "#000000", "#F0E442")

#: The line styles :func:`series_styles` cycles through once the colours of :data:`PALETTE` run out.
LINESTYLES = ("-", "--", ":", "-.")


def series_styles(n: int) -> list[dict]:
    """``n`` distinct styles, ``{"color": …, "ls": …}``, to pass to ``ax.plot(…, **style)``.

    Style i has colour ``PALETTE[i % 8]`` and line style ``LINESTYLES[i // 8]``: the first eight
    series are told apart by colour alone, the next eight are dashed, and so on, up to 32."""
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)):
        raise TypeError(f"series_styles: n must be an int, got {type(n).__name__}")
    if not 0 <= n <= len(PALETTE) * len(LINESTYLES):
        raise ValueError(f"series_styles: n must be in [0, {len(PALETTE) * len(LINESTYLES)}], got {n}")
    return [{"color": PALETTE[i % len(PALETTE)], "ls": LINESTYLES[i // len(PALETTE)]} for i in range(n)]


def _no_label(label: object) -> bool:
    return not label or str(label).startswith("_")


def _colour(colour: Any, alpha: float | None = None) -> str:  # any matplotlib colour
    rgba = mcolors.to_rgba(colour, alpha)
    return mcolors.to_hex(rgba, keep_alpha=rgba[3] < 1)


def _name(label: object) -> str:
    return "(unlabelled)" if _no_label(label) else repr(str(label))


def _marker(marker: object) -> str:
    return "none" if marker in (None, "", " ", "None", "none") else str(marker)


def _line_style(line: Line2D) -> tuple:
    return (_colour(line.get_color(), line.get_alpha()), line.get_linestyle(), _marker(line.get_marker()))


def _collection_colour(collection: Collection) -> str:
    face = collection.get_facecolor()
    colours = face if len(face) else collection.get_edgecolor()
    return _colour(tuple(colours[0])) if len(colours) else "none"  # type: ignore[arg-type]  # RGBA rows


def _collection_style(collection: Collection) -> tuple:
    from matplotlib.collections import LineCollection, PathCollection

    if isinstance(collection, PathCollection):
        paths = collection.get_paths()
        shape = str(hash(np.round(np.asarray(paths[0].vertices), 3).tobytes())) if paths else "none"
        return (_collection_colour(collection), "None", f"scatter {shape}")
    if isinstance(collection, LineCollection):
        colours = collection.get_color()
        # A LineCollection's get_linestyle() gives (offset, dashes) pairs, and get_color() RGBA rows;
        # matplotlib's annotations say line-style strings and any colour.
        offset, dashes = collection.get_linestyle()[0]  # type: ignore[misc, str-unpack]
        return (_colour(tuple(colours[0])) if len(colours) else "none",  # type: ignore[arg-type]
                "-" if dashes is None else str(dashes),
                "lines")
    return (_collection_colour(collection), "fill", str(collection.get_hatch()))


def _patch_style(patch: Patch) -> tuple:
    return (_colour(patch.get_facecolor()), "patch", str(patch.get_hatch()))


def _style_of(artist: Artist) -> tuple | None:
    from matplotlib.collections import Collection
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch

    if isinstance(artist, Line2D):
        return _line_style(artist)
    if isinstance(artist, Collection):
        return _collection_style(artist)
    if isinstance(artist, Patch):
        return _patch_style(artist)
    return None


def _describe(style: tuple) -> str:
    colour, line, marker = style
    if line == "patch":
        return f"patch colour {colour}" + ("" if marker == "None" else f", hatch {marker!r}")
    if line == "fill":
        return f"filled area colour {colour}"
    if marker.startswith("scatter"):
        return f"scatter colour {colour}"
    if marker == "lines":
        return f"line segments colour {colour}, dashes {line}"
    return f"colour {colour}, line {line!r}, marker {marker!r}"


def _legend_entries(fig: Figure) -> list[tuple[str, tuple | None]]:
    """(text, style of the drawn handle) of every entry of every legend of the figure."""
    legends = list(fig.legends) + [legend for ax in fig.axes if (legend := ax.get_legend()) is not None]
    entries = []
    for legend in legends:
        for handle, text in zip(legend.legend_handles, legend.get_texts()):
            if text.get_text().strip():
                entries.append((text.get_text(), None if handle is None else _style_of(handle)))
    return entries


def _axes_series(ax: Axes) -> tuple[list, list, list]:
    """(series, reference lines, patch groups) of one axes, each item (label, style, what)."""
    from matplotlib.collections import LineCollection, PolyCollection

    in_containers: set[int] = set()
    series: list[tuple[Any, tuple, str]] = []
    references: list[tuple[Any, tuple, str]] = []
    patches: dict[tuple, tuple[Any, tuple, str]] = {}
    for container in ax.containers:
        children = [child for child in container.get_children() if child is not None]
        in_containers.update(id(child) for child in children)
        styled = [child for child in children if _style_of(child) is not None]
        if styled and any(child.get_visible() for child in styled):
            series.append((container.get_label(), cast(tuple, _style_of(styled[0])), type(container).__name__))
    line_colours = set()
    for line in ax.lines:
        if id(line) in in_containers or not line.get_visible():
            continue
        style = _line_style(line)
        drawn = line.get_linestyle() not in ("None", "", " ") or style[2] != "none"
        points = len(np.atleast_1d(line.get_xdata()))
        x_data, y_data = line.get_transform().contains_branch_seperately(ax.transData)
        if not (x_data and y_data):  # axhline, axvline, axline: spans the axes
            references.append((line.get_label(), style, "reference line"))
        elif drawn and (points >= 2 or (points == 1 and style[2] != "none")):
            series.append((line.get_label(), style, "line"))
            line_colours.add(style[0][:7])
    for collection in ax.collections:
        if id(collection) in in_containers or not collection.get_visible():
            continue
        if collection.get_array() is not None:  # colour-mapped: its key is a colour bar
            continue
        style = _collection_style(collection)
        if (isinstance(collection, PolyCollection) and _no_label(collection.get_label())
                and style[0][:7] in line_colours):
            continue  # a band (fill_between) in its line's colour
        kind = "vertical/horizontal lines" if isinstance(collection, LineCollection) else type(collection).__name__
        series.append((collection.get_label(), style, kind))
    for patch in ax.patches:
        if id(patch) in in_containers or not patch.get_visible():
            continue
        style = _patch_style(patch)
        label = patch.get_label()
        known = patches.get(style)
        if known is None or (_no_label(known[0]) and not _no_label(label)):
            patches[style] = (label, style, "patches")
    return series, references, list(patches.values())


def check_figure(fig: Figure, *, name: str | None = None) -> None:
    """Check that a figure stands alone (issue 23): raise ValueError listing what does not.

    What is checked, per axes of ``fig`` (``fig.axes``, twins included):

    - **Series.** A series is a visible ``Line2D`` in data coordinates that is drawn (a line
      style or a marker) and carries data (at least two points, or one point with a marker), a
      container (``errorbar``, ``bar``, ``stem``: one series, its parts not counted apart), a
      collection (``scatter``, ``vlines``/``hlines``, a ``fill_between`` with a label or in a
      colour no line of the axes has), and the patches of one face colour and hatch, taken
      together (the obstacles of a maze are one series however many squares they have). Exempt:
      an unlabelled ``fill_between`` band in the colour of a line of its axes (it is that line's
      spread), colour-mapped artists (images, meshes, ``scatter(c=…)``: their key is a colour
      bar) and the axes of a colour bar, text, and empty lines (``plot([], [])``, legend proxies).
    - **Distinct styles.** No two series or reference lines of one axes share the style
      (colour with alpha, line style, marker; for patches face colour and hatch). Line width
      does not count. A custom dash pattern counts as ``"--"``. Reference lines of one style are
      one group (say, "targets 1% and 0.1%") and need one label between them.
    - **A legend entry for each.** Every series, patch group and reference line (``axhline``,
      ``axvline``, ``axline``) is in a legend of the figure (an axes' legend or ``fig.legend``,
      on any axes: one legend may serve all panels). A labelled one (a label not starting with
      ``"_"``, matplotlib's "no label") needs an entry with its label and, where the entry is
      drawn as a line or a patch, in its style; an unlabelled one an entry drawn in its style
      (a proxy handle, ``plt.Line2D([], [], color=…)`` or ``Patch(color=…)``).
    - **The setting in a title.** The figure has a suptitle, or every axes with series has a
      title (its own or that of a twin at the same position); and some title states a parameter
      as ``name = value`` (say ``γ = 0.99``): the setting must be on the figure.

    Parameters
    ----------
    fig : matplotlib.figure.Figure
        The figure, fully drawn (call after the last ``legend``).
    name : str, optional
        The figure's name, for the message (``save_figure`` passes its ``name``).

    Raises
    ------
    TypeError
        If ``fig`` is not a matplotlib Figure.
    ValueError
        Listing every problem, each naming the axes (index and title) and the series (label and style).
    """
    from matplotlib.figure import Figure

    if not isinstance(fig, Figure):
        raise TypeError(f"check_figure: fig must be a matplotlib Figure, got {type(fig).__name__}")
    entries = _legend_entries(fig)
    texts = {text for text, _ in entries}
    styles_by_text: dict[str, list[tuple | None]] = {}
    for text, style in entries:
        styles_by_text.setdefault(text, []).append(style)
    entry_styles = {style for _, style in entries if style is not None}
    problems = []
    titles = []
    suptitle = fig.get_suptitle().strip()
    if suptitle:
        titles.append(suptitle)
    positions_with_titles = set()
    for ax in fig.axes:
        title = " ".join(t for t in (ax.get_title(loc) for loc in ("left", "center", "right")) if t.strip())
        if title:
            titles.append(title)
            positions_with_titles.add(tuple(np.round(ax.get_position().bounds, 6)))
    for index, ax in enumerate(fig.axes):
        if getattr(ax, "_colorbar", None) is not None:  # a colour bar is a key, not a panel
            continue
        title = " ".join(t for t in (ax.get_title(loc) for loc in ("left", "center", "right")) if t.strip())
        where = f"axes {index}" + (f" ({title!r})" if title else "")
        series, references, patches = _axes_series(ax)
        items = series + patches + references
        if items and not suptitle and tuple(np.round(ax.get_position().bounds, 6)) not in positions_with_titles:
            problems.append(f"{where}: no title, and the figure has no suptitle")
        seen: dict[tuple, Any] = {}
        for label, style, kind in series + patches:
            if style in seen:
                problems.append(f"{where}: {kind} {_name(seen[style])} and {_name(label)} share the style "
                                f"{_describe(style)}")
            else:
                seen[style] = label
        reference_groups: dict[tuple, list[Any]] = {}
        for label, style, _ in references:
            if style in seen and style not in reference_groups:
                problems.append(f"{where}: reference line {_name(label)} has the style of series {_name(seen[style])}: "
                                f"{_describe(style)}")
            group = reference_groups.setdefault(style, [])
            group.append(label)
        for label, style, kind in series + patches:
            problems.extend(_legend_problem(where, kind, label, style, texts, styles_by_text, entry_styles))
        for style, labels in reference_groups.items():
            named = [label for label in labels if not _no_label(label)]
            if not named and style not in entry_styles:
                problems.append(f"{where}: reference line ({_describe(style)}) has no label and no legend entry")
            for label in named:
                problems.extend(_legend_problem(where, "reference line", label, style, texts, styles_by_text,
                                                entry_styles))
    if any(ax.lines or ax.collections or ax.patches or ax.containers for ax in fig.axes) and not any(
            "=" in title for title in titles):
        problems.append("no title states the setting as 'name = value' (e.g. 'γ = 0.99'); titles: "
                        + (", ".join(repr(t) for t in titles) or "none"))
    if problems:
        raise ValueError(f"figure {name or '(unnamed)'} does not stand alone:\n- " + "\n- ".join(problems))


def _legend_problem(where: str, kind: str, label: Any, style: tuple, texts: set[str],
                    styles_by_text: dict[str, list[tuple | None]], entry_styles: set[tuple]) -> list[str]:
    if _no_label(label):
        if style in entry_styles:
            return []
        return [f"{where}: unlabelled {kind} ({_describe(style)}) has no legend entry in its style"]
    if label not in texts:
        return [f"{where}: {kind} {label!r} ({_describe(style)}) has no legend entry"]
    def family(s: tuple | None) -> bool | None:  # entries are compared in style only with what they draw alike
        return None if s is None or s[1] == "fill" or s[2] == "lines" or s[2].startswith("scatter") else s[1] == "patch"

    comparable = [s for s in styles_by_text[label]
                  if s is not None and family(s) is not None and family(s) == family(style)]
    if comparable and style not in comparable:
        return [f"{where}: {kind} {label!r} is drawn in {_describe(style)}, its legend entry in "
                f"{_describe(comparable[0])}"]
    return []
