"""Numbers and tables of the benchmarks: summary statistics, aligned text and markdown.

Part of bench/ (not the installed package); the scripts run with ``PYTHONPATH=.``.
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path
from typing import Any, List, Optional, Sequence

import numpy as np


# ---------------------------------------------------------------- statistics
def finite(values: Sequence[float]) -> np.ndarray:
    """Return the finite entries of ``values`` as a float array."""
    a = np.asarray([v for v in values if v is not None], dtype=float)
    return a[np.isfinite(a)]


def mean_sd(values: Sequence[float], digits: int = 3) -> str:
    """Format the finite ``values`` as 'mean ± sd' (sample sd), or '—' if there are none."""
    a = finite(values)
    if a.size == 0:
        return '—'
    sd = float(np.std(a, ddof=1)) if a.size > 1 else 0.0
    return f'{np.mean(a):.{digits}f} ± {sd:.{digits}f}'


def median(values: Sequence[float]) -> float:
    """Median of the finite ``values`` (nan if none)."""
    a = finite(values)
    return float(np.median(a)) if a.size else float('nan')


def fmt(x: Optional[float], digits: int = 3, unit: str = '') -> str:
    """Format a number, or '—' for None / nan."""
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return '—'
    return f'{x:.{digits}f}{unit}'


def fmt_time(seconds: Optional[float]) -> str:
    """Format a duration with a unit suited to its size."""
    if seconds is None or not math.isfinite(seconds):
        return '—'
    if seconds < 1e-3:
        return f'{seconds * 1e6:.0f} µs'
    if seconds < 1.0:
        return f'{seconds * 1e3:.1f} ms'
    return f'{seconds:.2f} s'


def log_slope(x: Sequence[float], y: Sequence[float]) -> float:
    """Least-squares slope of log(y) against log(x): the measured exponent."""
    x = np.asarray(x, dtype=float)
    y = np.asarray(y, dtype=float)
    ok = np.isfinite(x) & np.isfinite(y) & (x > 0) & (y > 0)
    if ok.sum() < 2:
        return float('nan')
    return float(np.polyfit(np.log(x[ok]), np.log(y[ok]), 1)[0])


# -------------------------------------------------------------------- tables
class Table:
    """A table printed as aligned text and written as markdown."""

    def __init__(self, headers: Sequence[str], title: str = ''):
        self.headers = [str(h) for h in headers]
        self.rows: List[List[str]] = []
        self.title = title
        self.notes: List[str] = []

    def add(self, *cells: Any) -> None:
        """Append a row (cells are converted with ``str``)."""
        row = ['—' if c is None else str(c) for c in cells]
        if len(row) != len(self.headers):
            raise ValueError(f'row has {len(row)} cells, table has {len(self.headers)}')
        self.rows.append(row)

    def note(self, text: str) -> None:
        """Add a note printed under the table."""
        self.notes.append(text)

    def text(self) -> str:
        """Return the table as aligned plain text."""
        widths = [max(len(h), *(len(r[i]) for r in self.rows)) if self.rows else len(h)
                  for i, h in enumerate(self.headers)]
        line = '  '.join(h.ljust(w) for h, w in zip(self.headers, widths))
        out = [self.title] if self.title else []
        out += [line, '  '.join('-' * w for w in widths)]
        out += ['  '.join(c.ljust(w) for c, w in zip(r, widths)) for r in self.rows]
        out += self.notes
        return '\n'.join(out)

    def markdown(self, level: int = 3) -> str:
        """Return the table as GitHub markdown (with its title as a heading)."""
        esc = [h.replace('|', '\\|') for h in self.headers]
        out = [f'{"#" * level} {self.title}', ''] if self.title else []
        out += ['| ' + ' | '.join(esc) + ' |', '|' + '---|' * len(esc)]
        out += ['| ' + ' | '.join(c.replace('|', '\\|') for c in r) + ' |' for r in self.rows]
        if self.notes:
            out += [''] + self.notes
        return '\n'.join(out)


def bench_parser(doc: str, formatter_class=argparse.HelpFormatter) -> argparse.ArgumentParser:
    """Return a bench's argument parser, described by the first paragraph of its ``doc``."""
    return argparse.ArgumentParser(description=doc.split('\n\n')[0],
                                   formatter_class=formatter_class)


def quick_caps(args: argparse.Namespace, **caps: float) -> bool:
    """With ``--quick``, lower each named option to at most its smoke-run value.

    Returns ``args.quick``, for the overrides that are not caps.
    """
    if args.quick:
        for name, cap in caps.items():
            setattr(args, name, min(getattr(args, name), cap))
    return args.quick


def add_output_arguments(p: argparse.ArgumentParser, *, out_md: str, quick: str,
                         figures: Optional[str] = None) -> None:
    """Add ``--out-md`` (and ``--fig-dir`` if ``figures``) and ``--quick`` to a parser.

    A smoke run's figures are not results: with ``--quick`` nothing is written unless
    ``--out-md`` / ``--fig-dir`` is given, so a smoke run never overwrites the tables and
    figures committed in docs/. Call :func:`output_targets` after parsing.
    """
    p.add_argument('--out-md', default=None,
                   help=f"markdown output ('' to skip; default {out_md}, none with --quick)")
    if figures is not None:
        p.add_argument('--fig-dir', default=None,
                       help=f"figure folder ('' to skip; default {figures}, none with --quick)")
    p.add_argument('--quick', action='store_true', help=quick)
    p.set_defaults(out_md_default=out_md, fig_dir_default=figures)


def output_targets(args: argparse.Namespace) -> argparse.Namespace:
    """Resolve ``args.out_md`` (and ``args.fig_dir``): '' means write nothing."""
    for name in ('out_md', 'fig_dir'):
        default = getattr(args, name + '_default')
        if default is not None and getattr(args, name, None) is None:
            setattr(args, name, '' if args.quick else default)
    return args


def write_markdown(path: str, title: str, sections: Sequence[str]) -> None:
    """Write a markdown file made of a title and ``sections`` (creating its folder)."""
    target = Path(path)
    target.parent.mkdir(parents=True, exist_ok=True)
    body = f'# {title}\n\n' + '\n\n'.join(s.rstrip() for s in sections) + '\n'
    target.write_text(body, encoding='utf-8')


# ------------------------------------------------------------------ progress
def progress(iterable=None, **kwargs):
    """Return a tqdm progress bar (on stderr), or the iterable itself without tqdm."""
    try:
        from tqdm import tqdm
    except ImportError:  # pragma: no cover - tqdm is a requirement
        return iterable if iterable is not None else _NoBar()
    kwargs.setdefault('dynamic_ncols', True)
    kwargs.setdefault('leave', False)
    return tqdm(iterable, **kwargs)


class _NoBar:
    def update(self, n: int = 1) -> None:
        pass

    def set_postfix_str(self, text: str) -> None:
        pass

    def close(self) -> None:
        pass
