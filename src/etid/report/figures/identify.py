"""Figures and pages of the identification (:mod:`etid.identify`).

- :func:`profiles_figure`: one panel per profile — Δχ²/τ̄ against the parameter, the corrected
  pointwise threshold (3.84, solid), the naive one (3.84/τ̄, dotted) and the simultaneous one
  (dashed), the corrected 95 % interval shaded, the naive one darker, the bounds as grey
  bars, every profile point (each an exact-simulator optimum) as a dot, the optimum as a
  star; below it, the paths of the three parameters that move most along it (trade-offs, in
  fractions of their bound ranges).
- :func:`correlation_figure`: the local correlation matrix (corrected covariance).
- :func:`pair_figure`: the two-parameter profile, when computed.
- :func:`write_page`: the page of one trial (Markdown beside the PNGs).
- :func:`write_across`: the across-trials table, the agreement of repeated trials, and a
  forest plot of the intervals.
- :func:`write_sensitivity`: the global sensitivity heat map (:mod:`etid.identify.sensitivity`).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from etid._io import atomic_write_text
from etid.identify import across
from etid.identify.profile import IDENTIFIABLE, PRACTICAL, STRUCTURAL, plain_words
from etid.identify.result import IdentifyResult
from etid.identify.run import trade_offs
from etid.model.registry import REGISTRY
from etid.report.figures.six_panel import save_figure

COLOURS = {IDENTIFIABLE: "tab:green", PRACTICAL: "tab:orange", STRUCTURAL: "tab:red"}


def _scale(name: str) -> tuple[float, str]:
    """Display factor and unit: kPa for pressures, mN·m for the torque, else SI."""
    unit = REGISTRY[name].unit
    if unit == "Pa":
        return 1e-3, "kPa"
    if name == "Tau_coulomb":
        return 1e3, "mN·m"
    if name == "Rsource":
        return 1e-8, "1e8 Pa·s/m³"
    return 1.0, unit


def profiles_figure(result: IdentifyResult, path_stem: str | Path) -> list[Path]:
    """The profiles of one identification (see the module docstring)."""
    names = list(result.profiles)
    ncol = min(5, max(1, len(names)))
    nrow = math.ceil(len(names) / ncol)
    fig = Figure(figsize=(3.4 * ncol, 5.0 * nrow + 0.9))
    gs = fig.add_gridspec(3 * nrow, ncol, height_ratios=[2.2, 1.0, 0.6] * nrow, hspace=0.12)
    tau = float(result.thresholds["tau"])
    thr = result.thresholds
    moves = trade_offs(result)
    for k, name in enumerate(names):
        rec = result.profiles[name]
        r, c = divmod(k, ncol)
        ax = fig.add_subplot(gs[3 * r, c])
        axp = fig.add_subplot(gs[3 * r + 1, c], sharex=ax)
        f, unit = _scale(name)
        x = np.asarray(rec.values) * f
        d = (np.asarray(rec.chi2) - rec.chi2_ref) / tau
        top = max(
            2.0 * thr["pointwise"] / tau,
            min(1.1 * float(np.max(d)), 1.15 * thr["simultaneous"] / tau),
        )
        lo_b, hi_b = (b * f for b in rec.bounds)
        pad = 0.08 * max(x.max() - x.min(), 1e-12 * max(1.0, abs(x.max())))
        view = (x.min() - pad, x.max() + pad)
        for ci_key, alpha in (("pointwise", 0.18), ("pointwise_naive", 0.35)):
            lo, hi = rec.ci.get(ci_key, [None, None])
            a = lo_b if lo is None else lo * f
            b = hi_b if hi is None else hi * f
            ax.axvspan(a, b, color=COLOURS.get(rec.verdict, "grey"), alpha=alpha, lw=0)
        ax.axhline(thr["pointwise"] / tau, color="k", lw=1.0)
        ax.axhline(thr["pointwise_naive"] / tau, color="k", lw=0.8, ls=":")
        ax.axhline(thr["simultaneous"] / tau, color="k", lw=0.8, ls="--")
        ax.plot(x, np.clip(d, None, top), "-", color="tab:blue", lw=1.0)
        ax.plot(x, np.clip(d, None, top), ".", color="tab:blue", ms=5)
        i0 = int(np.argmin(d))
        ax.plot(x[i0], d[i0], "*", color="k", ms=9)
        for b, side in ((lo_b, "lower"), (hi_b, "upper")):
            if view[0] <= b <= view[1]:
                ax.axvline(b, color="0.35", lw=3, alpha=0.5)
                ax.text(
                    b,
                    0.97 * top,
                    " bound" if side == "lower" else "bound ",
                    fontsize=6.5,
                    ha="left" if side == "lower" else "right",
                    va="top",
                    color="0.3",
                )
        ax.set_xlim(*view)
        ax.set_ylim(-0.05 * top, top)
        jag = ", jagged" if rec.jagged else ""
        ax.set_title(f"{name}: {rec.verdict.replace('_', ' ')}{jag}", fontsize=8)
        if c == 0:
            ax.set_ylabel("Δχ² / τ̄")
        ax.tick_params(labelsize=7, labelbottom=False)
        for other, _ in moves.get(name, []):
            b = result.bounds[other]
            path = (np.asarray(rec.paths[other]) - b[0]) / (b[1] - b[0])
            axp.plot(x, path, ".-", ms=3, lw=0.8, label=other)
        axp.set_ylim(-0.05, 1.05)
        axp.set_xlabel(f"{name} [{unit}]", fontsize=8)
        axp.tick_params(labelsize=7)
        if c == 0:
            axp.set_ylabel("others\n(range fraction)", fontsize=7.5)
        if moves.get(name):
            axp.legend(fontsize=6, loc="best", frameon=False)
    fig.suptitle(
        f"{result.trial_id}: profile likelihoods on the exact simulator, Δχ²/τ̄ (τ̄ = {tau:.1f}).\n"
        "Lines: 95 % pointwise corrected (solid), naive (dotted), simultaneous (dashed); "
        "shaded: corrected interval (darker: naive); dots: re-optimised points; star: minimum",
        fontsize=8.5,
        y=1 - 0.12 / fig.get_figheight(),
        va="top",
    )
    h = fig.get_figheight()
    fig.subplots_adjust(left=0.06, right=0.99, top=1 - 1.25 / h, bottom=0.1 / h, wspace=0.3)
    return save_figure(fig, Path(path_stem), formats=("png",), close=True)


def correlation_figure(result: IdentifyResult, path_stem: str | Path) -> list[Path]:
    """Heat map of the local correlation matrix (blank: undetermined)."""
    loc = result.local
    if loc is None:
        return []
    C = np.asarray(loc.correlation, float)
    n = len(loc.names)
    fig = Figure(figsize=(0.55 * n + 2.5, 0.55 * n + 1.5))
    ax = fig.add_subplot(1, 1, 1)
    im = ax.imshow(np.ma.masked_invalid(C), cmap="RdBu_r", vmin=-1, vmax=1)
    for i in range(n):
        for j in range(n):
            if np.isfinite(C[i, j]):
                ax.text(
                    j,
                    i,
                    f"{C[i, j]:.2f}",
                    ha="center",
                    va="center",
                    fontsize=6.5,
                    color="w" if abs(C[i, j]) > 0.6 else "k",
                )
    ax.set_xticks(range(n), loc.names, rotation=60, ha="right", fontsize=8)
    ax.set_yticks(range(n), loc.names, fontsize=8)
    fig.colorbar(im, ax=ax, shrink=0.8, label="correlation")
    ax.set_title(
        f"{result.trial_id}: local correlations (Fisher information of the exact simulator)",
        fontsize=9,
    )
    fig.tight_layout()
    return save_figure(fig, Path(path_stem), formats=("png",), close=True)


def pair_figure(result: IdentifyResult, path_stem: str | Path) -> list[Path]:
    """Contours of the two-parameter profile (Δχ²/τ̄), with the 95 % regions."""
    pr = result.pair
    if pr is None:
        return []
    tau = float(result.thresholds["tau"])
    fx, ux = _scale(pr.names[0])
    fy, uy = _scale(pr.names[1])
    X, Y = np.meshgrid(np.asarray(pr.x) * fx, np.asarray(pr.y) * fy)
    Z = (np.asarray(pr.chi2) - result.chi2_ref) / tau
    fig = Figure(figsize=(5.5, 4.5))
    ax = fig.add_subplot(1, 1, 1)
    cs = ax.contourf(X, Y, np.clip(Z, 0, None), levels=20, cmap="viridis_r")
    fig.colorbar(cs, ax=ax, label="Δχ² / τ̄")
    from scipy import stats

    ax.contour(X, Y, Z, levels=[float(stats.chi2.ppf(0.95, 2))], colors="w", linewidths=1.5)
    ax.plot(X.ravel(), Y.ravel(), "k.", ms=2)
    ax.set_xlabel(f"{pr.names[0]} [{ux}]")
    ax.set_ylabel(f"{pr.names[1]} [{uy}]")
    ax.set_title(
        f"{result.trial_id}: two-parameter profile (local r = {pr.correlation:+.2f}); "
        "white: 95 % joint region",
        fontsize=8.5,
    )
    fig.tight_layout()
    return save_figure(fig, Path(path_stem), formats=("png",), close=True)


def _f(v: float | None, name: str) -> str:
    if v is None or not np.isfinite(v):
        return "open"
    f, _ = _scale(name)
    return f"{v * f:.4g}"


def page_markdown(result: IdentifyResult, figures: dict[str, str]) -> str:
    """The Markdown page of one identification."""
    nc = result.noise
    thr = result.thresholds
    lines = [
        f"# Identifiability of {result.trial_id}",
        "",
        f"Fit `{result.fit_file}` (checksum {result.fit_sha256[:12]}…). Likelihood: "
        f"{result.likelihood}. χ² at the fit's values {result.chi2_fit:.1f} (the fit's noise "
        f"levels), {result.chi2_fit_ml:.1f} (re-estimated ones); after refinement "
        f"{result.chi2_opt:.1f}, lowest seen {result.chi2_ref:.1f} ({result.n_data} samples, "
        f"{len(result.estimated)} variables; {result.restarts} restart(s) of the profiles).",
        "",
        "**Noise correction** (effective sample size, integrated autocorrelation time of the "
        "residuals): "
        + ", ".join(
            f"{s} τ = {nc['tau'][s]:.1f} (N_eff {nc['n_effective'][s]:.0f} of {nc['n']})"
            for s in nc["tau"]
        )
        + f"; pooled τ̄ = {nc['tau_pooled']:.1f}. Δχ² thresholds: pointwise "
        f"{thr['pointwise_naive']:.2f} naive → {thr['pointwise']:.1f} corrected; simultaneous "
        f"(k = {thr['k']}) {thr['simultaneous_naive']:.1f} → {thr['simultaneous']:.1f}.",
        "",
        "## Verdicts",
        "",
        "| parameter | unit | value | 95 % (corrected) | 95 % (naive) | simultaneous | verdict |",
        "|---|---|---|---|---|---|---|",
    ]
    for row in result.parameters():
        n = row["name"]
        _, unit = _scale(n)
        lo, hi = row["ci95"]
        nlo, nhi = row["ci95_naive"]
        slo, shi = row["ci95_simultaneous"]
        lines.append(
            f"| {n} | {unit} | {_f(row['value'], n)} | [{_f(lo, n)}, {_f(hi, n)}] | "
            f"[{_f(nlo, n)}, {_f(nhi, n)}] | [{_f(slo, n)}, {_f(shi, n)}] | "
            f"{row['verdict'].replace('_', ' ')}{' (jagged)' if row['jagged'] else ''} |"
        )
    lines += ["", "In words:", ""]
    lines += [f"- {plain_words(rec, REGISTRY[n].unit)}" for n, rec in result.profiles.items()]
    moves = trade_offs(result)
    lines += ["", "## Trade-offs along the profiles", ""]
    lines.append(
        "What moves most (in fractions of its bound range) while a parameter crosses its "
        "corrected 95 % interval:"
    )
    lines.append("")
    for n, mv in moves.items():
        if mv:
            lines.append(f"- {n}: " + ", ".join(f"{o} {m:.2f}" for o, m in mv))
    if result.local is not None:
        lines += ["", "## Local analysis at the optimum", ""]
        lines += [f"- sloppiest: {d.text}" for d in result.local.sloppy]
        lines += [f"- stiffest: {d.text}" for d in result.local.stiff]
        a, b, r = result.local.most_correlated_pair(
            [n for n in result.local.names if REGISTRY[n].role == "free"]
        )
        lines.append(f"- most correlated free pair: {a} and {b}, r = {r:+.2f}")
        with_effect = {
            k: v
            for k, v in result.local.step_disagreement.items()
            if np.isfinite(result.local.stderr.get(k, np.nan))
        } or result.local.step_disagreement
        worst = max(with_effect.items(), key=lambda kv: kv[1])
        lines.append(
            "- sensitivities at the adaptive steps and a tenth of them disagree by up to "
            f"{worst[1]:.0%} of the column norm ({worst[0]}): the hybrid model's switching"
        )
        sm = result.local.smooth
        if sm is not None:
            lines.append(
                f"- the exact simulator's sensitivities against the smooth model's CasADi "
                f"derivatives (smoothing {sm.smoothing:g}): cosine "
                + ", ".join(f"{k} {v:.3f}" for k, v in sm.cosine.items())
                + "; norm ratio (smooth/exact) "
                + ", ".join(f"{k} {v:.2f}" for k, v in sm.norm_ratio.items())
            )
    lines += ["", "## Figures", ""]
    lines += [f"![{k}]({v})" for k, v in figures.items()]
    return "\n".join(lines) + "\n"


def write_page(result: IdentifyResult, stem: str | Path) -> list[Path]:
    """``<stem>.profiles.png``, ``<stem>.correlation.png`` (and ``.pair.png``) and the page
    ``<stem>.identify.md``."""
    stem = Path(stem)
    written: list[Path] = []
    figs: dict[str, str] = {}
    for key, fn in (
        ("profiles", profiles_figure),
        ("correlation", correlation_figure),
        ("pair", pair_figure),
    ):
        paths = fn(result, stem.with_name(f"{stem.name}.{key}"))
        written += paths
        if paths:
            figs[key] = paths[0].name
    page = stem.with_name(f"{stem.name}.identify.md")
    atomic_write_text(page, page_markdown(result, figs))
    return [*written, page]


def forest_figure(results: Sequence[IdentifyResult], path_stem: str | Path) -> list[Path]:
    """Per parameter, each trial's value and corrected 95 % interval (open ends to the
    bound, drawn thin), coloured by verdict, on the bound range."""
    names: list[str] = []
    for r in results:
        names += [n for n in r.profiles if n not in names]
    ncol = min(5, len(names)) or 1
    nrow = math.ceil(len(names) / ncol)
    fig = Figure(figsize=(3.2 * ncol, 0.28 * len(results) * nrow + 1.5 * nrow))
    axes = fig.subplots(nrow, ncol, squeeze=False)
    for k, name in enumerate(names):
        ax = axes[divmod(k, ncol)]
        f, unit = _scale(name)
        for i, r in enumerate(results):
            rec = r.profiles.get(name)
            if rec is None:
                continue
            lo, hi = rec.ci.get("pointwise", [None, None])
            blo, bhi = rec.bounds
            col = COLOURS.get(rec.verdict, "grey")
            a = (blo if lo is None else lo) * f
            b = (bhi if hi is None else hi) * f
            ax.plot([a, b], [i, i], "-", color=col, lw=3 if rec.verdict == IDENTIFIABLE else 1.2)
            ax.plot(r.best.get(name, rec.value_opt) * f, i, "o", color="k", ms=3)
        ax.set_yticks(range(len(results)), [r.trial_id for r in results], fontsize=7)
        ax.invert_yaxis()
        ax.set_title(name, fontsize=9)
        ax.set_xlabel(unit, fontsize=8)
        ax.tick_params(axis="x", labelsize=7)
    for k in range(len(names), nrow * ncol):
        axes[divmod(k, ncol)].set_visible(False)
    fig.suptitle(
        "Across trials: corrected 95 % intervals (thick green: identifiable; thin orange: open "
        "to the bound; red: flat)",
        fontsize=10,
    )
    fig.tight_layout()
    return save_figure(fig, Path(path_stem), formats=("png",), close=True)


def write_across(results: Sequence[IdentifyResult], stem: str | Path) -> list[Path]:
    """``<stem>.md`` (verdict table, agreement of repeated trials, pooled heterogeneity) and
    ``<stem>.png`` (forest plot)."""
    stem = Path(stem)
    table = across.verdict_table(results)
    agreement = across.agreement_table(results)
    overall = across.overall_heterogeneity(agreement)
    paths = forest_figure(results, stem)
    text = [
        "# Identifiability across trials",
        "",
        "Corrected pointwise 95 % intervals (`id`: identifiable, `open`: practically "
        "non-identifiable, `flat`: structurally non-identifiable; `·` an open end; `J` a "
        "jagged profile; `M` the lowest χ² found lies outside the interval: another basin).",
        "",
        across.markdown(table),
        "",
        "## Do repeated trials of a tube agree?",
        "",
        across.markdown(agreement),
        "",
        f"Pooled over {overall.get('tests', 0)} tests: Q = {overall['Q']:.4g} on "
        f"{overall['df']} degrees of freedom, p = {overall['p']:.3g}, I² = {overall['I2']:.2f} "
        f"({overall.get('disagree', 0)} tests with p < 0.05).",
        "",
        f"![forest]({paths[0].name})" if paths else "",
    ]
    page = stem.with_suffix(".md")
    atomic_write_text(page, "\n".join(text) + "\n")
    return [*paths, page]


def write_sensitivity(res, stem: str | Path) -> list[Path]:
    """Heat map of total-order (Sobol') or μ* (Morris, normalised) indices: parameters ×
    behaviours and fit errors; ``<stem>.png`` and ``<stem>.md``."""
    from etid.identify import sensitivity

    stem = Path(stem)
    df = res.index_table()
    fig = Figure(figsize=(1.0 * len(df.columns) + 3, 0.5 * len(df.index) + 2))
    ax = fig.add_subplot(1, 1, 1)
    M = df.to_numpy(float)
    im = ax.imshow(
        M,
        aspect="auto",  # cells fill the axes (square ones left a third of the figure blank)
        cmap="magma_r",
        vmin=0,
        vmax=max(1.0, float(np.nanmax(M))) if res.method == "sobol" else 1.0,
    )
    for i in range(M.shape[0]):
        for j in range(M.shape[1]):
            if np.isfinite(M[i, j]):
                ax.text(
                    j,
                    i,
                    f"{M[i, j]:.2f}",
                    ha="center",
                    va="center",
                    fontsize=7,
                    color="w" if M[i, j] > 0.5 else "k",
                )
    ax.set_xticks(
        range(len(df.columns)),
        [sensitivity.LABELS.get(c, c) for c in df.columns],
        rotation=40,
        ha="right",
        fontsize=8,
    )
    ax.set_yticks(range(len(df.index)), df.index, fontsize=8)
    fig.colorbar(im, ax=ax, shrink=0.8, label=res.index_label)
    ax.set_title(f"Which parameter drives which behaviour ({res.describe()})", fontsize=9)
    fig.tight_layout()
    paths = save_figure(fig, stem, formats=("png",), close=True)
    page = stem.with_suffix(".md")
    atomic_write_text(page, sensitivity.markdown(res) + f"\n\n![sensitivity]({paths[0].name})\n")
    return [*paths, page]
