"""``mdfilm analyze DIR [--frames SPEC] [--export vtk,xyz]``: analyse a run directory.

Writes ``DIR/analysis/summary.json`` (regime coefficients with their windows and
uncertainties, transitions, ratios to the theory, Archimedes residual statistics, edge
retraction, energies, wrinkled zone, stress and height profiles at the selected frames) and the
figures (``force.png``, ``stress.png``, ``profile.png``, ``energies.png``, ``sheet_top_*.png``,
``sheet_side_*.png``); ``--export vtk`` adds ``analysis/vtk/frame_*.vtu`` and ``series.pvd``,
``--export xyz`` adds ``analysis/frames.extxyz``. See :mod:`mdfilm.analysis.report`.

Exit status: 0 on success; 2 with ``mdfilm: error: <one line>`` when DIR is not a run
directory, its force.csv is damaged, the output folder cannot be written or an option is
malformed; 1 when the analysis itself fails. A directory that a live run is writing, or that
a killed run left unfinished, is analysed as it is, with a one-line note on stderr.
"""
from __future__ import annotations

from pathlib import Path

import click

from ._errors import fail as _fail


def _check_writable(out: Path) -> None:
    """Exit 2 (one line naming --out) when the output folder cannot be written."""
    import tempfile

    try:
        out.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryFile(dir=out):
            pass
    except OSError as e:
        _fail(f"--out {out}: cannot write there ({e.strerror or type(e).__name__}); "
              "pass --out a writable folder")


def _state_note(directory: Path) -> str | None:
    """One line when DIR is not a finished run: being written now, or left unfinished."""
    from mdfilm.io import runfiles as rf
    from mdfilm.io.lock import describe_owner, owner_state

    state, owner = owner_state(directory)
    if state == "live":
        return (f"{directory} is being written by a live run ({describe_owner(owner)}): "
                "analysing the records written so far")
    final = (directory / rf.FORCE_CSV).is_file() and (directory / rf.TRAJECTORY).is_file()
    if not final and (directory / (rf.FORCE_CSV + rf.PARTIAL)).is_file():
        return (f"{directory} holds an unfinished run (killed, interrupted or failed: see its "
                "run.log): analysing its partial results; 'mdfilm run CONFIG --out "
                f"{directory} --resume' continues it")
    return None



def _g(x, unit=""):
    return "n/a" if x is None else f"{x:.4g}{(' ' + unit) if unit else ''}"


def _report_lines(s: dict) -> list[str]:
    lines = ["regime  coefficient                     window (m)              "
             "theory        ratio"]
    for name, r in s["regimes"].items():
        if r.get("value") is None:
            lines.append(f"{name:<7} n/a: {r.get('reason')}")
            continue
        v = f"{r['value']:.4g} ± {r['uncertainty']:.2g} {r['unit']}"
        w = f"{r['window'][0]:.3g} .. {r['window'][1]:.3g}"
        ratio = "n/a" if r.get("ratio") is None else \
            f"{r['ratio']:.3g} ± {r['ratio_uncertainty']:.2g}"
        lines.append(f"{name:<7} {v:<31} {w:<23} {_g(r.get('prediction')):<13} {ratio}")
    lines.append("transition   measured (m)              predicted (m)          ratio")
    for name, t in s["transitions"].items():
        if t.get("value") is None:
            lines.append(f"{name:<12} n/a: {t.get('reason')}")
            continue
        p = t.get("prediction")
        ps = (f"{p[0]:.3g} .. {p[1]:.3g}" if isinstance(p, list) else _g(p))
        ratio = "n/a" if t.get("ratio") is None else \
            f"{t['ratio']:.3g} ± {t['ratio_uncertainty']:.2g}"
        lines.append(f"{name:<12} {t['value']:.4g} ± {t['uncertainty']:.2g}".ljust(39)
                     + f"{ps:<23}{ratio}")
    a = s.get("archimedes", {})
    if a.get("n"):
        lines.append(f"Archimedes |F - rho g V|/F: median {_g(a['median'])}, max {_g(a['max'])}"
                     f" over {a['n']} records")
    e = s.get("edge", {}).get("deepest")
    if e:
        lines.append(f"edge at the deepest frame: W = {_g(e['edge_radius'], 'm')}, retraction "
                     f"{_g(e['retraction'], 'm')} (geometric model {_g(e['model_retraction'], 'm')})")
    return lines


@click.command("analyze")
@click.argument("directory", metavar="DIR")
@click.option("--frames", "frames", default="auto", show_default=True,
              help="Frames for the stress/profile plots, sheet pictures and exports: 'auto' "
                   "(four, spread in log depth), 'all', 'last', or indices and ranges such as "
                   "'0,5,-1' or '10:40:5'.")
@click.option("--export", "export", default="", metavar="vtk,xyz",
              help="Also export the selected frames: 'vtk' (.vtu per frame + series.pvd, "
                   "ParaView) and/or 'xyz' (extended XYZ, OVITO).")
@click.option("--out", "out", default=None, metavar="DIR",
              help="Output folder (default DIR/analysis).")
@click.option("--no-pictures", is_flag=True, help="Skip the PNGs.")
@click.option("-q", "--quiet", is_flag=True, help="Print nothing but errors.")
def analyze(directory, frames, export, out, no_pictures, quiet):
    """Analyse the run directory DIR: regime fits, transitions, stresses, energies, figures."""
    from mdfilm.analysis.reader import NotARunDirectory
    from mdfilm.analysis.report import analyze_run
    from mdfilm.config import ConfigError

    from mdfilm.io.runfiles import ForceCSVError

    log = (lambda s: None) if quiet else (lambda s: click.echo(s))
    d = Path(directory)
    if d.is_dir():
        _check_writable(Path(out) if out is not None else d / "analysis")
        note = _state_note(d)
        if note:
            click.echo(f"mdfilm: note: {note}", err=True)
    try:
        summary = analyze_run(directory, out=out, frames=frames,
                              export=[e for e in export.split(",") if e.strip()], log=log,
                              pictures=not no_pictures)
    except (NotARunDirectory, ForceCSVError) as e:
        _fail(str(e))
    except ConfigError as e:
        _fail(f"{directory}: the run's stored config is invalid: {e}")
    except ValueError as e:
        msg = str(e)
        if msg.startswith("--frames") or msg.startswith("--export"):
            _fail(msg)
        _fail(f"analysis failed: {msg}", 1)
    except (OSError, RuntimeError, KeyError) as e:
        _fail(f"analysis failed: {type(e).__name__}: {e}", 1)
    if not quiet:
        for ln in _report_lines(summary):
            click.echo(ln)
