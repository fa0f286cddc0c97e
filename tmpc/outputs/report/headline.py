"""The report's summary and the README's headline block: three sentences, the terms, the table.

The three sentences say what was reproduced and what was not; every number in
them is read from ``accuracy.csv``, ``speedups.csv`` and ``sweep.csv`` of the
headline protocol (:attr:`ReportContext.headline`, the paper's ``closed_loop``)
and the other protocol. :data:`TERMS` defines, before the table, every term its
rows use. The table has one column per protocol.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from tmpc import paper
from tmpc.experiments.sweep import PIPELINE_METHODS
from tmpc.outputs.figures.learning import reduction_values
from tmpc.outputs.report.claims import scores
from tmpc.outputs.report.context import ReportContext, certified, number, pct, table, times
from tmpc.outputs.schemas import ROBOTS, ordered

__all__ = [
    "BASELINE",
    "TERMS",
    "baseline_clause",
    "headline_sentences",
    "summary_lines",
    "summary_section",
    "terms_lines",
]

#: The terms the summary table uses, defined in the order they first appear.
TERMS: tuple[tuple[str, str], ...] = (
    ("protocol", "how the test problems are drawn. *Closed loop* is the paper's: the "
     "parameters θ (state and reference) that an MPC visits along episodes started from "
     "random initial states, split into training and test data by episode. *i.i.d.* draws θ "
     "independently from the robot's box; it shows how the method generalises."),
    ("paper-formula speedup", "the paper's accounting: the solver's time on the full QP "
     "divided by α·t_reduced + (1 − α)·(t_reduced + t_full), where α is the share of "
     "problems whose first reduced QP was accepted. It counts solver time only."),
    ("end-to-end speedup", "the wall time of building and solving the full QP divided by "
     "the wall time of a whole TransformerMPC step: prediction, building the QP, the reduced "
     "solve, verification against every constraint, and repair or fallback."),
    ("cold / hot", "a solve from scratch, or one that reuses the solver's persistent "
     "workspace from the previous problem (DAQP's model, qpOASES's hot start; `full_hot`)."),
    ("certified step over lean hot DAQP", "the step benchmark (`tmpc bench step`): the wall "
     "time of one MPC step of a lean hot-started DAQP loop — a persistent `daqp.Model`, θ → "
     "(f, bounds) as precomputed affine maps, update + solve from the previous step's "
     "workspace — divided by that of `tmpc.StepController.step` (the previous step's shifted "
     "active set, then the transformer's, each certified, then a dual active-set method "
     "warm-started from them; DAQP only for numerical trouble); the median and the 99th "
     "percentile over the stream's steps."),
    ("analytic (`kkt`, `kkt_hot`)", "the reduced QP solved in closed form from the predicted "
     "active set (the paper's Lemma 2); `kkt_hot` falls back to the hot full solve when the "
     "guess is rejected."),
    ("reduction", "the mean share of inequality rows removed before the reduced solve, at the "
     "coverage threshold (the probability threshold the controller uses, chosen on "
     "validation data so that the predicted set contains the true one)."),
    ("exact accuracy", "the share of test problems whose predicted active set (rows with "
     "probability ≥ 0.5) equals the true one; *non-empty sets*: only the problems with at "
     "least one active row."),
    ("certified", "the answer satisfies the original QP's optimality conditions (KKT "
     "residuals), checked on every answer."),
)  # fmt: skip


#: Largest gap (percentage points) to the paper's accuracy still called "close to" it.
CLOSE_POINTS = 5.0
#: How each protocol draws its test problems, in plain words (the first sentence's).
_DRAWN = {
    "closed_loop": "test problems met along MPC episodes, as in the paper",
    "iid": "test problems drawn independently from a box of states",
}
#: The paper's transformer accuracy (Fig. 6), robot → %.
TRANSFORMER = paper.ACCURACY["transformer"]
#: The strongest baseline of ``accuracy.csv`` (closed loop only), and its name in the headline.
BASELINE = "previous_shifted"
BASELINE_NAME = "the previous step's active set shifted by one stage"


def terms_lines() -> list[str]:
    """:data:`TERMS` as a Markdown list."""
    return ["Terms used below:", "", *(f"- **{term}**: {text}" for term, text in TERMS), ""]


def _triple(values: dict[str, float], percent: bool = False) -> str:
    """``a / b / c`` over the robots present, in the paper's order."""
    return " / ".join(pct(values[r], percent) for r in ordered(values, ROBOTS))


def _robots(values: dict[str, float]) -> str:
    return " / ".join(ordered(values, ROBOTS))


def _accuracy_sentence(ctx: ReportContext) -> str:
    accuracy = ctx.frame("accuracy.csv", ctx.headline)
    if accuracy is None:
        return (
            f"Accuracy is not measured on the {ctx.name(ctx.headline)} protocol yet "
            "(`accuracy.csv`: `tmpc train`)."
        )
    ours = scores(accuracy, "transformer", "exact_accuracy")
    theirs = {
        r: paper.ACCURACY["transformer"][r] for r in ours if r in paper.ACCURACY["transformer"]
    }
    gaps = [abs(100 * ours[r] - theirs[r]) for r in theirs]
    close = "close to" if gaps and max(gaps) <= CLOSE_POINTS else "against"
    text = (
        f"On the {ctx.name(ctx.headline)} protocol ({_DRAWN.get(ctx.headline, 'its own draws')}),"
        f" the transformer predicts the exact active set of {_triple(ours)} of the test problems "
        f"({_robots(ours)}), {close} the paper's {_triple(theirs, True)}"
    )
    text += baseline_clause(ours, scores(accuracy, BASELINE, "exact_accuracy"))
    sweep = ctx.frame("sweep.csv", ctx.headline)
    if sweep is not None:
        pipeline = sweep[sweep["method"].isin(PIPELINE_METHODS)]
        bad = int((~certified(pipeline)).sum())
        text += (
            f"; {bad} of TransformerMPC's {len(pipeline)} timed answers failed the optimality check"
        )
    return text + "."


def baseline_clause(ours: dict[str, float], baseline: dict[str, float]) -> str:
    """``, but below the previous step's active set shifted by one stage, which is right
    on …``: the transformer's exact accuracy (``ours``) against :data:`BASELINE`'s
    (``baseline``), robot by robot, compared as written (one decimal); empty without it."""
    robots = [r for r in ours if r in baseline]
    if not robots:
        return ""
    groups: dict[str, list[str]] = {}
    for robot in robots:
        mine, theirs = round(100 * ours[robot], 1), round(100 * baseline[robot], 1)
        relation = "above" if mine > theirs else "below" if mine < theirs else "level with"
        groups.setdefault(relation, []).append(robot)
    values = _triple({r: baseline[r] for r in robots})
    if robots != list(ours):
        values += f" ({' / '.join(robots)})"
    (first, names), *rest = groups.items()
    if not rest:
        joint = "but" if first == "below" else "and"
        return f", {joint} {first} {BASELINE_NAME}, which is right on {values}"
    text = f", {first} {BASELINE_NAME} on {' / '.join(names)}"
    text += "".join(f" and {relation} it on {' / '.join(more)}" for relation, more in rest)
    return text + f"; that baseline is right on {values}"


def _empty_sentence(ctx: ReportContext) -> str:
    accuracy = ctx.frame("accuracy.csv", ctx.headline)
    if accuracy is None:
        return ""
    empty = {r: 1 - v for r, v in scores(accuracy, "transformer", "share_nonempty").items()}
    naive = scores(accuracy, "all_inactive", "exact_accuracy")
    nonempty = scores(accuracy, "transformer", "exact_accuracy_nonempty")
    parts = []
    if empty:
        parts.append(f"{_triple(empty)} of these problems have no active constraint at all")
    if naive:
        parts.append(f"always predicting none is already right on {_triple(naive)}")
    if nonempty:
        parts.append(
            f"on the problems with at least one active constraint the transformer is right on "
            f"{_triple(nonempty)}"
        )
    others = [p for p in ctx.protocols("accuracy.csv") if p != ctx.headline]
    if others and (other := ctx.frame("accuracy.csv", others[0])) is not None:
        values = scores(other, "transformer", "exact_accuracy")
        parts.append(f"on the {ctx.name(others[0])} protocol it scores {_triple(values)}")
    if not parts:
        return ""
    return "For comparison, " + "; ".join(parts) + "."


def _speed_sentence(ctx: ReportContext) -> str:
    speedups = ctx.frame("speedups.csv", ctx.headline)
    if speedups is None:
        return "Speedups are not measured yet (`speedups.csv`: `tmpc bench sweep`)."
    cells = len(speedups)
    formula = speedups.get("speedup_tmpc_paper", pd.Series(dtype=float))
    reference = speedups.get("paper_speedup", pd.Series(np.nan, index=speedups.index))
    faster = int((formula > 1).sum())
    reached = int((formula >= reference).sum())
    end = int((speedups.get("speedup_tmpc", pd.Series(dtype=float)) > 1).sum())
    verdict = (
        "are reproduced" if reached == cells else "are partly reproduced"
        if 2 * reached >= cells else "are not reproduced"
    )  # fmt: skip
    return (
        f"The paper's speedups {verdict}: counting solver time only, as the paper does, "
        f"TransformerMPC is faster than the solver alone in {faster} of {cells} solver–robot "
        f"pairs and as fast as the paper says in {reached}; counting everything a controller "
        f"pays at each step, it is faster in {end} of {cells}."
    )


def _step_medians(ctx: ReportContext, protocol: str) -> dict[str, tuple[float, float]]:
    """Robot → (median, p99) speedup of ``tmpc_step`` over ``daqp_lean_hot`` on ``protocol``."""
    from tmpc.outputs.report.step_section import step_speedups

    frame = ctx.csv("step.csv")
    if frame is None or "protocol" not in frame.columns:
        return {}
    block = frame[frame["protocol"] == protocol]
    pairs = {r: step_speedups(block[block["robot"] == r]) for r in ordered(block["robot"], ROBOTS)}
    return {robot: pair for robot, pair in pairs.items() if pair is not None}


def _step_sentence(ctx: ReportContext) -> str:
    closed = _step_medians(ctx, ctx.headline)
    if not closed:
        return ""
    medians = {robot: pair[0] for robot, pair in closed.items()}
    iid = {robot: pair[0] for robot, pair in _step_medians(ctx, "iid").items()}

    def speeds(values: dict[str, float]) -> str:
        return " / ".join(times(values[r]) for r in ordered(values, ROBOTS))

    text = (
        f"Beyond the paper, tmpc's certified step (`tmpc.StepController`: the previous step's "
        f"shifted active set, then the transformer's, each certified, then a dual active-set "
        f"method warm-started from them) is "
        f"{speeds(medians)} as fast at the median as a lean hot-started DAQP loop along "
        f"closed-loop trajectories ({_robots(medians)})"
    )
    if iid:
        text += f", and {speeds(iid)} on the i.i.d. test split"
    return text + " (above 1×: faster), every answer exact."


def _step_rows(ctx: ReportContext, protocols: list[str]) -> list[list[str]]:
    per_protocol = [_step_medians(ctx, p) for p in protocols]
    rows = []
    for robot in ROBOTS:
        cells = [
            f"{times(pairs[robot][0])} / {times(pairs[robot][1])}" if robot in pairs else "–"
            for pairs in per_protocol
        ]
        if any(c != "–" for c in cells):
            rows.append([f"certified step over lean hot DAQP (median / p99), {robot}",
                         "(not compared)", *cells, "§1"])  # fmt: skip
    return rows


def headline_sentences(ctx: ReportContext) -> list[str]:
    """The three plain sentences: accuracy, what it means, speed (on a smoke run, led by
    :meth:`ReportContext.smoke_mark`)."""
    sentences = [_accuracy_sentence(ctx), _empty_sentence(ctx), _speed_sentence(ctx)]
    return [ctx.smoke_mark() + " ".join(s for s in sentences if s), ""]


def _span(values: pd.Series | None) -> str:
    values = values.dropna() if values is not None else pd.Series(dtype=float)
    return f"{times(values.min())}–{times(values.max())}" if len(values) else "–"


def _time_rows(ctx: ReportContext, protocols: list[str]) -> list[list[str]]:
    rows = []
    for column, claim, paper_column in (
        ("speedup_tmpc_paper", "paper-formula speedup", "paper_speedup"),
        ("speedup_tmpc", "end-to-end speedup", None),
    ):
        for robot in ROBOTS:
            blocks = [ctx.frame("speedups.csv", p) for p in protocols]
            blocks = [b[b["robot"] == robot] if b is not None else None for b in blocks]
            if all(b is None or b.empty for b in blocks):
                continue
            mine = [_span(b.get(column)) if b is not None else "–" for b in blocks]
            reference = next((b for b in blocks if b is not None and not b.empty), None)
            theirs = (
                _span(reference.get(paper_column))
                if paper_column and reference is not None
                else "(not reported)"
            )
            rows.append([f"{claim}, {robot} (range over the solvers)", theirs, *mine, "§1"])
    return rows


def _fastest_cells(ctx: ReportContext, protocol: str) -> dict[str, str]:
    """Per robot: the best TransformerMPC backend against the fastest plain solver."""
    from tmpc.outputs.report.per_solver import fastest

    speedups = ctx.frame("speedups.csv", protocol)
    cells = {}
    for robot, best in (fastest(speedups) if speedups is not None else {}).items():
        (full_solver, full), (hot_solver, hot) = best["full"], best["full_hot"]
        (tmpc_solver, tmpc), (kkt_solver, kkt) = best["tmpc"], best["kkt"]
        hot_solver_kkt, hot_kkt = best["kkt_hot"]
        if np.isfinite(hot_kkt) and not hot_kkt >= kkt:
            kkt_solver, kkt = f"{hot_solver_kkt}, `kkt_hot`", hot_kkt
        hot_text = f"; over {hot_solver} hot {times(hot / tmpc)} / {times(hot / kkt)}"
        cells[robot] = (
            f"tmpc ({tmpc_solver}) {times(full / tmpc)}, analytic ({kkt_solver}) "
            f"{times(full / kkt)} over {full_solver} cold" + (hot_text if np.isfinite(hot) else "")
        )
    return cells


def _learning_rows(ctx: ReportContext, protocols: list[str]) -> list[list[str]]:
    rows = []
    fastest = [_fastest_cells(ctx, p) for p in protocols]
    for robot in ordered([r for cells in fastest for r in cells], ROBOTS):
        rows.append([f"end to end over the fastest plain solver, {robot}", "(not compared)",
                     *(cells.get(robot, "–") for cells in fastest), "§1"])  # fmt: skip
    reductions = [
        reduction_values(ctx.frame("accuracy.csv", p), ctx.frame("speedups.csv", p),
                         ctx.cards_of(p))
        for p in protocols
    ]  # fmt: skip
    reductions = [v.set_index("robot") if len(v) else pd.DataFrame() for v in reductions]
    for robot in ordered([r for v in reductions for r in v.index], ROBOTS):
        mine = [pct(v.loc[robot].get("predicted", np.nan), True) if robot in v.index else "–"
                for v in reductions]  # fmt: skip
        rows.append([f"reduction, {robot}", pct(paper.REDUCTION.get(robot), True), *mine, "§2"])
    for model, column, claim, reference in (
        ("transformer", "exact_accuracy", "transformer exact accuracy", TRANSFORMER),
        ("all_inactive", "exact_accuracy", "always-empty predictor exact accuracy", {}),
        (BASELINE, "exact_accuracy", "previous-step shifted active set exact accuracy", {}),
        ("transformer", "exact_accuracy_nonempty", "transformer exact accuracy, non-empty sets",
         {}),
    ):  # fmt: skip
        values = [scores(ctx.frame("accuracy.csv", p), model, column) for p in protocols]
        for robot in ordered([r for v in values for r in v], ROBOTS):
            theirs = pct(reference[robot], True) if robot in reference else "(not reported)"
            rows.append([f"{claim}, {robot}", theirs,
                         *(pct(v.get(robot, np.nan)) for v in values), "§3"])  # fmt: skip
    return rows


def _loss_rows(ctx: ReportContext, protocols: list[str]) -> list[list[str]]:
    rows = []
    sweeps = [ctx.frame("sweep.csv", p) for p in protocols]
    if any(s is not None for s in sweeps):
        cells = []
        for sweep in sweeps:
            pipeline = sweep[sweep["method"].isin(PIPELINE_METHODS)] if sweep is not None else None
            bad = int((~certified(pipeline)).sum()) if pipeline is not None else None
            cells.append("–" if pipeline is None else f"{bad} of {len(pipeline)}")
        rows.append(["no loss: uncertified TransformerMPC answers", "(not stated)", *cells, "§4"])
    rest = ["(not run)"] * (len(protocols) - 1)
    closed = ctx.csv("closed_loop.csv")
    if closed is not None:
        from tmpc.experiments.closed_loop import trajectory_gaps

        gap = number(trajectory_gaps(closed)["max_state_gap"].max())
        rows.append(["no loss: largest closed-loop state gap", "(not stated)", gap, *rest, "§4"])
    nmpc = ctx.csv("nmpc.csv")
    if nmpc is not None:
        from tmpc.experiments.nmpc import summarise

        summary = summarise(nmpc)
        k = summary["obstacles"].max()
        learned = summary[(summary["obstacles"] == k) & (summary["method"] == "learned")]
        value = times(learned["speedup"].iloc[0]) if len(learned) else "–"
        rows.append([f"NMPC speedup (ratio of mean times), learned removal, K = {k}",
                     "(no number)", value, *["(own scenes)"] * len(rest), "§5"])  # fmt: skip
    return rows


def summary_lines(ctx: ReportContext) -> list[str]:
    """The three sentences, the terms and the table (no heading): report and README."""
    protocols = ctx.protocols() or [ctx.headline]
    rows = [
        *_time_rows(ctx, protocols),
        *_step_rows(ctx, protocols),
        *_learning_rows(ctx, protocols),
        *_loss_rows(ctx, protocols),
    ]
    if not rows:
        return ["*No results yet: run `./reproduce.sh`.*", ""]
    headers = ["claim", "paper", *(f"ours: {ctx.label(p)}" for p in protocols), "details"]
    step = _step_sentence(ctx)
    return [
        *headline_sentences(ctx),
        *terms_lines(),
        *([ctx.smoke_mark() + step, ""] if step else []),
        *table(headers, rows, "l" * (len(headers) - 1)),
    ]


def summary_section(ctx: ReportContext) -> list[str]:
    """The report's summary: one row per claim, the paper's figure, ours per protocol."""
    return ["## Summary", "", *summary_lines(ctx)]
