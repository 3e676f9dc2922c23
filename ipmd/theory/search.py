"""A search for violations of the bound forms of Theorem 3.6 over small MDPs.

For every setting (|𝒮|, |𝒜|, N, order, π₀ kind) a batch of random MDPs is screened, then, for
each form and iterate, :func:`scipy.optimize.differential_evolution` refines the most violating
setting over the MDP's parameters (transition logits, rewards in [0, 1], γ and, for a biased π₀,
its logits), and the winner is re-run exactly to the full horizon. The ratio reported is

    max_{k ≤ horizon} error_k / bound_k,   error_k = min_{1≤t≤k} e_t (best) or max_{1≤t≤k} e_t (worst),

with e_t = f(π*) − f(π_t) under ρ*, the stationary distribution of π* (Eq. 2.5). A ratio above 1
is a counterexample to that form for that iterate.

Runs are batched: all MDPs of one shape advance together, one batched linear solve per
iteration (``_batched_errors``), which equals :func:`ipmd.ipmd` to rounding (a test checks it).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, cast

import numpy as np
import pandas as pd
from scipy.optimize import differential_evolution
from tqdm.auto import tqdm

from .._core.validate import progress_disable
from ..evaluation.exact import optimal_objective
from ..problems.mdp import MultiTaskMDP
from ..schedules.orders import task_sequence
from . import bounds

__all__ = ["search_violations", "ORDER_KINDS"]

#: How the search draws tasks. "skewed" is the deterministic Assumption-1 order
#: 0, 0, 1, …, N−1, 0, 0, 1, … (task 0 twice per window of τ = N + 1).
ORDER_KINDS = ("cyclic", "shuffled", "bounded", "skewed")
FORM_NAMES = ("theorem_3_6", "proof_final", "corrected", "repaired")
_LOGIT = 6.0  # transition logits in [−6, 6]: every P(s'|s,a) > 0, so ρ* is unique
_BIAS = 7.0  # biased π₀: log-probabilities in [−7, 0] before normalisation


@dataclass(frozen=True)
class _Setting:
    n_states: int
    n_actions: int
    n_tasks: int
    order: str
    tau: int  # τ of Assumption 1 for the thesis' forms, the block length for repaired
    forms: tuple[str, ...]
    biased: bool
    gamma_range: tuple[float, float]

    @property
    def size(self) -> int:
        S, A, N = self.n_states, self.n_actions, self.n_tasks
        return S * A * S + N * S * A + 1 + (S * A if self.biased else 0)

    def box(self) -> list[tuple[float, float]]:
        S, A, N = self.n_states, self.n_actions, self.n_tasks
        box = [(-_LOGIT, _LOGIT)] * (S * A * S) + [(0.0, 1.0)] * (N * S * A) + [self.gamma_range]
        return box + ([(-_BIAS, 0.0)] * (S * A) if self.biased else [])

    def decode(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(M, size) parameters → P (M, S, A, S), R (M, N, S, A), γ (M,), log π₀ (M, S, A)."""
        S, A, N = self.n_states, self.n_actions, self.n_tasks
        M = x.shape[0]
        cut = np.cumsum([S * A * S, N * S * A, 1])
        logits = x[:, : cut[0]].reshape(M, S, A, S)
        P = np.exp(logits - logits.max(axis=3, keepdims=True))
        P /= P.sum(axis=3, keepdims=True)
        R = x[:, cut[0] : cut[1]].reshape(M, N, S, A)
        gamma = x[:, cut[1]]
        if self.biased:
            z = x[:, cut[2] :].reshape(M, S, A)
            log_pi0 = z - np.log(np.exp(z).sum(axis=2, keepdims=True))
        else:
            log_pi0 = np.full((M, S, A), -np.log(A))
        return P, R, gamma, log_pi0


def _settings(states: Sequence[int], actions: Sequence[int], tasks: Sequence[int], orders: Sequence[str],
              pi0: Sequence[str], gamma_range: tuple[float, float]) -> list[_Setting]:
    out = []
    for S in states:
        for A in actions:
            for N in tasks:
                for order in orders:
                    if N == 1 and order != "cyclic":
                        continue  # with one task every order is the cyclic one
                    for kind in pi0:
                        biased = kind == "biased"
                        runs: list[tuple[int, tuple[str, ...]]]
                        if order == "cyclic":
                            runs = [(N, FORM_NAMES)]
                        elif order == "shuffled":  # Assumption 1 holds with τ = 2N − 1; blocks of N
                            runs = [(2 * N - 1, FORM_NAMES[:3]), (N, ("repaired",))]
                        else:  # bounded, skewed: Assumption 1 with τ = N + 1, not block orders
                            runs = [(N + 1, FORM_NAMES[:3])]
                        for tau_, forms in runs:
                            out.append(_Setting(S, A, N, order, tau_, forms, biased, gamma_range))
    return out


def _task_sequences(setting: _Setting, M: int, K: int, rng: np.random.Generator) -> np.ndarray:
    N, order = setting.n_tasks, setting.order
    if order == "cyclic":
        return np.tile(np.arange(K) % N, (M, 1))
    if order == "skewed":
        window = np.concatenate(([0, 0], np.arange(1, N)))
        return np.tile(np.resize(window, K), (M, 1))
    if order == "shuffled":
        return np.stack([task_sequence("shuffled", N, K, rng) for _ in range(M)])
    return np.stack([task_sequence("bounded", N, K, rng, tau=setting.tau) for _ in range(M)])


def _batched_errors(P: np.ndarray, R: np.ndarray, gamma: np.ndarray, rho: np.ndarray, log_pi0: np.ndarray,
                    tasks: np.ndarray, alphas: np.ndarray, f_star: np.ndarray) -> np.ndarray:
    """e_t = f* − f(π_t), t = 0..K, of exact IPMD on a batch of same-shape MDPs (M, K+1).

    The same arithmetic as :func:`ipmd.ipmd`: Q of the drawn task from the values of π_t, the
    log-space KL step π_{t+1} ∝ π_t exp(α_t Q), f under ``rho``.
    """
    M, S, A, _ = P.shape
    K = tasks.shape[1]
    rows = np.arange(M)
    eye = np.eye(S)
    reward_sum = R.sum(axis=1)
    g = gamma[:, None, None]
    log_pi = log_pi0.copy()
    pi = np.exp(log_pi)
    f = np.empty((M, K + 1))
    rhs = np.empty((M, S, 2))
    for t in range(K + 1):
        P_pi = np.matmul(pi[:, :, None, :], P)[:, :, 0, :]  # Σₐ π(a|s) P(·|s, a)
        rhs[:, :, 0] = (reward_sum * pi).sum(axis=2)
        task_reward = R[rows, tasks[:, min(t, K - 1)]]
        rhs[:, :, 1] = (task_reward * pi).sum(axis=2)
        V = np.linalg.solve(eye - g * P_pi, rhs)
        f[:, t] = (rho * V[:, :, 0]).sum(axis=1)
        if t == K:
            break
        q = task_reward + g * np.matmul(P, V[:, None, :, 1:2])[..., 0]
        z = log_pi + alphas[:, t, None, None] * q
        z -= z.max(axis=2, keepdims=True)
        weights = np.exp(z)
        total = weights.sum(axis=2, keepdims=True)
        pi = weights / total
        log_pi = z - np.log(total)
    return f_star[:, None] - f


def _problem(setting: _Setting, x: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray,
                                                         np.ndarray, np.ndarray, np.ndarray]:
    """Decode a batch and compute ρ*, f*, gap0 and D0 for each member."""
    P, R, gamma, log_pi0 = setting.decode(x)
    M, S = P.shape[0], setting.n_states
    rho = np.empty((M, S))
    f_star = np.empty(M)
    gap0 = np.empty(M)
    D0 = np.empty(M)
    for m in range(M):
        mdp = MultiTaskMDP(P[m], R[m], float(gamma[m]), np.full(S, 1.0 / S))
        star = bounds.rho_star(mdp)
        rho[m] = star.distribution
        f_star[m] = optimal_objective(mdp.with_rho(star.distribution))
        gap0[m], D0[m] = bounds.problem_terms(mdp, np.exp(log_pi0[m]))
    return P, R, gamma, log_pi0, rho, f_star, gap0, D0


def _ratios(setting: _Setting, x: np.ndarray, K: int, horizon: int, rng: np.random.Generator,
            exact: bool = False) -> dict[tuple[str, str], tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]]:
    """For each (form, iterate): (ratio, k at the maximum, error there, γ) per member.

    With ``exact=False`` (screening) the run has K iterations and the worst iterate's ratio is
    max_{t≤K} e_t / bound(horizon), a lower bound of the ratio at the horizon; with
    ``exact=True``, K = horizon and every ratio is the exact maximum over k ≤ horizon.
    """
    P, R, gamma, log_pi0, rho, f_star, gap0, D0 = _problem(setting, x)
    M = x.shape[0]
    tasks = _task_sequences(setting, M, K, rng)
    alphas = np.tile(2.0 / np.sqrt(np.arange(K) + setting.tau + 1.0), (M, 1))  # steps.theorem(τ)
    errors = np.maximum(_batched_errors(P, R, gamma, rho, log_pi0, tasks, alphas, f_star), 0.0)[:, 1:]
    best = np.minimum.accumulate(errors, axis=1)
    worst = np.maximum.accumulate(errors, axis=1)
    ks = np.arange(1, K + 1)
    out = {}
    for form in setting.forms:
        start = bounds.FORMS[form].min_k
        ratio = {"best": np.zeros(M), "worst": np.zeros(M)}
        at = {"best": np.zeros(M, dtype=np.int64), "worst": np.zeros(M, dtype=np.int64)}
        err = {"best": np.zeros(M), "worst": np.zeros(M)}
        for m in range(M):
            # cyclic or shuffled: block orders
            kw: dict[str, Any] = {"order": setting.order} if form == "repaired" else {}
            curve = bounds.evaluate_form(form, setting.n_tasks, setting.tau, float(gamma[m]), ks[start - 1:],
                                         float(gap0[m]), float(D0[m]), **kw)
            r_best = best[m, start - 1:] / curve
            i = int(np.argmax(r_best))
            ratio["best"][m], at["best"][m], err["best"][m] = r_best[i], ks[start - 1 + i], best[m, start - 1 + i]
            if exact:
                r_worst = worst[m, start - 1:] / curve
                i = int(np.argmax(r_worst))
                at_worst = start - 1 + i
                ratio["worst"][m], at["worst"][m], err["worst"][m] = r_worst[i], ks[at_worst], worst[m, at_worst]
            else:
                at_horizon = bounds.evaluate_form(form, setting.n_tasks, setting.tau, float(gamma[m]), horizon,
                                                  float(gap0[m]), float(D0[m]), **kw)
                ratio["worst"][m], at["worst"][m], err["worst"][m] = worst[m, -1] / at_horizon, horizon, worst[m, -1]
        for which in ("best", "worst"):
            out[(form, which)] = (ratio[which], at[which], err[which], gamma)
    return out


def search_violations(*, states: Sequence[int] = (2, 3, 4, 5), actions: Sequence[int] = (2, 3),
                      tasks: Sequence[int] = (1, 2, 3), orders: Sequence[str] = ORDER_KINDS,
                      pi0: Sequence[str] = ("uniform", "biased"), gamma_range: tuple[float, float] = (0.1, 0.99),
                      horizon: int = 10**5,
                      screen_horizon: int = 1_000, population: int = 16, generations: int = 8,
                      seed: int = 0, progress: bool | None = False) -> pd.DataFrame:
    """The largest error/bound ratio found for every bound form and iterate (best, worst).

    Parameters
    ----------
    states, actions, tasks : sequences of int
        |𝒮|, |𝒜| and N of the settings searched (every combination).
    orders : sequence of str
        Among ``ORDER_KINDS``. ``repaired`` is evaluated on the block orders only (cyclic, and
        shuffled with blocks of N); the thesis' forms with τ of Assumption 1 (N for cyclic,
        2N − 1 for shuffled, N + 1 for bounded and skewed).
    pi0 : sequence of {"uniform", "biased"}
        π₀ uniform, or with log-probabilities searched in [−7, 0].
    gamma_range : (float, float)
        The interval γ is searched in.
    horizon : int
        Largest k; the winners are re-run exactly to it.
    screen_horizon, population, generations : int
        Iterations of the screening runs, the batch size of the screening and of each
        differential-evolution generation, and the number of generations.
    seed : int
        Seeds every random choice (screening draws, orders, the optimiser).
    progress : bool or None
        tqdm bars over the screening and the refinement on stderr: True always, False (the
        default) never, None only when stderr is a terminal (tqdm's ``disable=None``;
        ``ipmd._core.validate.progress_disable``).

    Returns
    -------
    pandas.DataFrame
        One row per (form, iterate): ``ratio`` (exact, at the horizon), the ``k`` and ``error``
        where it is largest, ``bound`` there, and the setting that produced it (``S``, ``A``,
        ``N``, ``order``, ``tau``, ``pi0``, ``gamma``) with ``evaluations``, the number of MDPs
        run.
    """
    if not (isinstance(horizon, int) and isinstance(screen_horizon, int) and 2 <= screen_horizon <= horizon):
        raise ValueError(f"need integers 2 <= screen_horizon <= horizon, got {screen_horizon}, {horizon}")
    unknown = set(orders) - set(ORDER_KINDS)
    if unknown:
        raise ValueError(f"orders must be among {ORDER_KINDS}, got {sorted(unknown)}")
    if set(pi0) - {"uniform", "biased"}:
        raise ValueError(f"pi0 must hold 'uniform' and/or 'biased', got {pi0!r}")
    if not (0 < gamma_range[0] <= gamma_range[1] < 1):
        raise ValueError(f"gamma_range must lie in (0, 1), got {gamma_range!r}")
    if population < 5 or generations < 0:
        raise ValueError(f"need population >= 5 and generations >= 0, got {population}, {generations}")
    disable = progress_disable(progress)
    rng = np.random.default_rng(seed)
    settings = _settings(states, actions, tasks, orders, pi0,
                         cast(tuple[float, float], tuple(float(g) for g in gamma_range)))  # (low, high)
    evaluations = 0
    # Screening: a random batch per setting; remember the best member per (form, iterate).
    leaders: dict[tuple[str, str], tuple[float, _Setting, np.ndarray]] = {}
    for setting in tqdm(settings, desc="screening", disable=disable, leave=False):
        box = np.array(setting.box())
        x = box[:, 0] + (box[:, 1] - box[:, 0]) * rng.random((population, setting.size))
        evaluations += population
        for key, (ratio, *_rest) in _ratios(setting, x, screen_horizon, horizon, rng).items():
            i = int(np.argmax(ratio))
            if key not in leaders or ratio[i] > leaders[key][0]:
                leaders[key] = (float(ratio[i]), setting, x)
    # Refinement: differential evolution from the leading setting's batch, for each target.
    rows = []
    for (form, which), (_, setting, x0) in tqdm(sorted(leaders.items()), desc="refining", disable=disable,
                                                 leave=False):
        sub_seed = int(rng.integers(2**32))

        def objective(xt: np.ndarray, setting: _Setting = setting, key: tuple[str, str] = (form, which),
                      sub_seed: int = sub_seed) -> np.ndarray:
            ratio = _ratios(setting, xt.T, screen_horizon, horizon, np.random.default_rng(sub_seed))[key][0]
            return -np.log(np.maximum(ratio, 1e-300))

        if generations:
            result = differential_evolution(objective, setting.box(), init=x0, maxiter=generations, seed=sub_seed,
                                            polish=False, vectorized=True, updating="deferred", tol=0.0)
            evaluations += result.nfev
            winner = np.vstack([result.x, x0])
        else:
            winner = x0
        exact = _ratios(setting, winner, horizon, horizon, np.random.default_rng(sub_seed), exact=True)
        ratio, at, err, gamma = exact[(form, which)]
        i = int(np.argmax(ratio))
        rows.append({
            "form": form, "iterate": which, "ratio": float(ratio[i]), "k": int(at[i]), "error": float(err[i]),
            "bound": float(err[i] / ratio[i]) if ratio[i] > 0 else float("inf"),
            "S": setting.n_states, "A": setting.n_actions, "N": setting.n_tasks, "order": setting.order,
            "tau": setting.tau, "pi0": "biased" if setting.biased else "uniform", "gamma": float(gamma[i]),
            "status": bounds.FORMS[form].status,
        })
    frame = pd.DataFrame(rows)
    frame["evaluations"] = evaluations  # MDPs run in the whole search
    return frame
