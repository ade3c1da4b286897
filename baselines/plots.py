"""The paper's figures from evaluation results (Matplotlib, the ``plots`` extra).

Per scenario and protocol: thrust magnitude and components (Figs. 4, 5, 8), r, theta_dot and r_dot
against the reference (Figs. 6, 7, 9, 10) and the sliding variables s1, s2 (Fig. 11).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

#: Which of the paper's figures each of our panels corresponds to, per scenario.
PAPER_FIGURES = {
    "paper-leo": {"thrust": "Figs. 4-5", "states": "Figs. 6-7"},
    "paper-geo": {"thrust": "Fig. 8", "states": "Figs. 9-10", "sliding": "Fig. 11"},
}


def pyplot():
    """matplotlib's pyplot on the Agg backend (files, no window), or ImportError naming the extra."""
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError as exc:  # pragma: no cover - depends on the installation
        raise ImportError("--plots needs matplotlib: pip install 'orbit-env[plots]'") from exc
    return plt


def _step_times(episode) -> np.ndarray:
    return episode.times[:-1]


def write_figures(results: dict, directory: str) -> list[Path]:
    """Write PNGs for every (protocol, scenario) in ``results``; returns their paths."""
    plt = pyplot()
    out = Path(directory)
    out.mkdir(parents=True, exist_ok=True)
    paths = []
    for protocol, by_scenario in results.items():
        for scenario_id, rows in by_scenario.items():
            # The impulsive method's flown finite burns are not one of the paper's curves.
            flown = [r for r in rows if r.episode is not None and r.method != "impulsive"]
            if not flown:
                continue
            figs = PAPER_FIGURES.get(scenario_id, {})
            paths.append(_thrust_figure(plt, out, scenario_id, protocol, flown, figs.get("thrust", "")))
            paths.append(_state_figure(plt, out, scenario_id, protocol, flown, figs.get("states", "")))
            sliding = [r for r in flown if "s1" in r.episode.extras]
            if sliding:
                paths.append(_sliding_figure(plt, out, scenario_id, protocol, sliding, figs.get("sliding", "Fig. 11")))
    return paths


def _thrust_figure(plt, out, scenario_id, protocol, rows, paper_ref):
    fig, axes = plt.subplots(3, 1, figsize=(8, 9), sharex=True)
    for row in rows:
        t = _step_times(row.episode)
        u = row.episode.thrusts * 1e3  # m/s^2 reads better than km/s^2
        axes[0].step(t, np.hypot(u[:, 0], u[:, 1]), where="post", label=row.method)
        axes[1].step(t, u[:, 0], where="post", label=row.method)
        axes[2].step(t, u[:, 1], where="post", label=row.method)
    limit = rows[0].episode.scenario.thrust_limit * 1e3
    axes[0].axhline(limit, color="k", lw=0.8, ls=":", label="thrust bound")
    for ax, label in zip(axes, ("|u| (m/s²)", "u_r (m/s²)", "u_θ (m/s²)")):
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=8)
    axes[-1].set_xlabel("t (s)")
    fig.suptitle(f"{scenario_id}, {protocol} protocol: thrust acceleration (cf. paper {paper_ref})")
    return save_figure(plt, fig, out / f"{scenario_id}-{protocol}-thrust.png")


def _state_figure(plt, out, scenario_id, protocol, rows, paper_ref):
    fig, axes = plt.subplots(3, 1, figsize=(8, 9), sharex=True)
    t_end = max(r.episode.times[-1] for r in rows)
    scenario = rows[0].episode.scenario
    t_ref = np.linspace(0.0, t_end, 600)
    x_ref = scenario.reference_trajectory.state(t_ref)
    panels = ((0, "r (km)", 1.0), (3, "θ̇ (rad/s)", 1.0), (2, "ṙ (km/s)", 1.0))
    for ax, (index, label, scale) in zip(axes, panels):
        ax.plot(t_ref, x_ref[:, index] * scale, "k--", lw=1, label="reference x_d")
        for row in rows:
            ax.plot(row.episode.times, row.episode.states[:, index] * scale, label=row.method)
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=8)
    axes[-1].set_xlabel("t (s)")
    fig.suptitle(f"{scenario_id}, {protocol} protocol: r, θ̇, ṙ against the reference (cf. paper {paper_ref})")
    return save_figure(plt, fig, out / f"{scenario_id}-{protocol}-states.png")


def _sliding_figure(plt, out, scenario_id, protocol, rows, paper_ref):
    fig, axes = plt.subplots(2, 1, figsize=(8, 6), sharex=True)
    for row in rows:
        t = _step_times(row.episode)
        for ax, key in zip(axes, ("s1", "s2")):
            values = np.asarray(row.episode.extras[key])
            ax.plot(t[: len(values)], values, label=row.method)
    for ax, key in zip(axes, ("s₁", "s₂")):
        ax.set_ylabel(key)
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=8)
    axes[-1].set_xlabel("t (s)")
    fig.suptitle(f"{scenario_id}, {protocol} protocol: sliding variables (cf. paper {paper_ref})")
    return save_figure(plt, fig, out / f"{scenario_id}-{protocol}-sliding.png")


def write_family_histogram(evaluation, directory: str) -> Path:
    """A histogram of delta-V / floor per method over a family evaluation's successful episodes."""
    plt = pyplot()
    out = Path(directory)
    out.mkdir(parents=True, exist_ok=True)
    fig, ax = plt.subplots(figsize=(8, 5))
    ratios = {}
    for j, name in enumerate(evaluation.methods):
        values = [rows[j].ratio_to_floor for rows in evaluation.rows
                  if rows[j].ratio_to_floor is not None and (rows[j].success or rows[j].success is None)]
        if values:
            ratios[name] = np.array(values)
    if ratios:
        low = min(v.min() for v in ratios.values())
        high = max(v.max() for v in ratios.values())
        bins = np.linspace(low, max(high, low * (1 + 1e-6)), 40)
        for name, values in ratios.items():
            analytic = all(rows[j].success is None for rows in evaluation.rows
                           for j in [evaluation.methods.index(name)])
            note = "analytic, not flown" if analytic else f"{values.size} of {len(evaluation.rows)} succeed"
            ax.hist(values, bins=bins, histtype="step", lw=1.5, label=f"{name} ({note})")
    ax.axvline(1.0, color="k", lw=0.8, ls=":", label="floor")
    ax.set_xlabel("ΔV ÷ minimum-fuel floor (successful episodes; impulsive: every member)")
    ax.set_ylabel("episodes")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    ax.set_title(f"{evaluation.family}, {evaluation.split} split, {len(evaluation.rows)} members, "
                 f"{evaluation.protocol} protocol")
    return save_figure(plt, fig, out / f"{evaluation.family}-{evaluation.split}-ratio.png")


def save_figure(plt, fig, path: Path) -> Path:
    """Lay ``fig`` out, write it to ``path`` (PNG, 110 dpi) and close it; returns the path."""
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def write_perturbed_spread(by_scenario: dict, methods: list[str], preset: str, directory: str) -> list[Path]:
    """Per scenario, the spread of the final states under ``preset``: each draw's terminal position
    error against its velocity error, one colour per method, the success box (the scenario's
    tolerances) dashed. Returns the PNGs' paths (``<scenario>-perturbed-<preset>.png``)."""
    from orbit_env import get_scenario

    plt = pyplot()
    out = Path(directory)
    out.mkdir(parents=True, exist_ok=True)
    paths = []
    for scenario_id, rows in by_scenario.items():
        scenario = get_scenario(scenario_id) if isinstance(scenario_id, str) else scenario_id
        fig, ax = plt.subplots(figsize=(7, 5.5))
        for method, row in zip(methods, rows):
            if isinstance(row, str) or not row.position_error_km:
                continue
            position = np.maximum(np.array(row.position_error_km), 1e-6)
            velocity = np.maximum(np.array(row.velocity_error_km_s) * 1e3, 1e-6)
            ax.scatter(position, velocity, s=12, alpha=0.6,
                       label=f"{method} ({100 * row.success_rate:.0f} % succeed)")
        tolerance_km = getattr(scenario, "position_tolerance", None)
        tolerance_m_s = getattr(scenario, "velocity_tolerance", None)
        if tolerance_km is not None:
            ax.axvline(tolerance_km, color="k", ls="--", lw=1)
            ax.axhline(tolerance_m_s * 1e3, color="k", ls="--", lw=1)
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel("terminal position error, km")
        ax.set_ylabel("terminal velocity error, m/s")
        ax.set_title(f"{scenario_id} under '{preset}': the final state of every draw\n(success inside the dashed box)", fontsize=10)
        ax.legend(fontsize=7, loc="upper left")
        paths.append(save_figure(plt, fig, out / f"{scenario_id}-perturbed-{preset}.png"))
    return paths
