"""Plots of the identification: convergence (Fig. 3.5) and open-loop prediction vs recording."""
from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from .problem import IdentificationProblem
from .rcga import IdentificationResult
from .validation import Prediction


def plot_prediction(problem: IdentificationProblem, predictions: Mapping[str, Prediction], path: str, *,
                    labels: Mapping[str, str] | None = None, title: str | None = None) -> str:
    """Predicted vs recorded piston position (top) and the prediction errors (bottom), in mm.
    Saved with the Agg backend; returns ``path``."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    labels = dict(labels or {})
    t = np.arange(len(problem.y_measured)) * problem.dt
    fig, (ax, ae) = plt.subplots(2, 1, figsize=(8, 6), sharex=True, gridspec_kw={'height_ratios': [2, 1]})
    ax.plot(t, 1e3 * problem.y_measured, color='k', lw=1.6, label='recorded y')
    for k, (label, p) in enumerate(predictions.items()):
        name = labels.get(label, label)
        ls = ('-', '--', '-.', ':')[k % 4]
        ax.plot(t, 1e3 * p.y, color=f'C{k}', ls=ls, lw=1.1, label=f'{name} (Is {p.Is:.3g} m s, IAE {p.IAE:.3g})')
        ae.plot(t, 1e3 * (p.y - problem.y_measured), color=f'C{k}', ls=ls, lw=1.0)
    ax.set_ylabel('y [mm]')
    ax.legend(fontsize=7, loc='upper right')
    ax.grid(True, alpha=0.3)
    ae.set_ylabel('prediction - recorded [mm]')
    ae.set_xlabel('t [s]')
    ae.grid(True, alpha=0.3)
    ax.set_title(title or 'open-loop prediction of the recorded run', fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def plot_convergence(result: IdentificationResult | Mapping[str, IdentificationResult], path: str, *,
                     title: str | None = None, log: bool = True) -> str:
    """Fig. 3.5-like plot: minimum Is per generation (every run faint, the median and the best over runs bold).

    ``result`` may be a mapping label -> result to overlay several models (e.g. CFF and OSFF).
    Saved with the Agg backend; returns ``path``.
    """
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    items = result.items() if isinstance(result, Mapping) else [(result.kind.upper(), result)]
    fig, ax = plt.subplots(figsize=(7, 4.5))
    for k, (label, res) in enumerate(items):
        color = f'C{k}'
        g = np.arange(res.history.shape[1])
        for h in res.history:
            ax.plot(g, h, color=color, alpha=0.12, lw=0.7)
        ax.plot(g, np.median(res.history, axis=0), color=color, lw=2.0,
                label=f'{label}: median of {len(res.runs)} runs')
        ax.plot(g, res.convergence, color=color, lw=1.2, ls='--', label=f'{label}: minimum over runs')
    ax.set_xlabel('Generation')
    ax.set_ylabel('minimum $I_s$ in the generation [m s]')
    if log:
        ax.set_yscale('log')
    ax.grid(True, which='both', alpha=0.3)
    ax.legend()
    ax.set_title(title or 'RCGA parameter estimation (cf. thesis Fig. 3.5)')
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path
