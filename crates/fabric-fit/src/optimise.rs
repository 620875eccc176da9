//! The refinement: argmin over the unconstrained coordinates of [`crate::reparam`], with
//! either L-BFGS on the sum of squares, or a Gauss–Newton trust region (Steihaug's CG on
//! JᵀJ), which the forward-mode Jacobian makes available at the price of one render.

use crate::error::{FitError, Result};
use crate::objective::{Objective, Terms};
use crate::reparam::{apply, Layout};
use argmin::core::{
    CostFunction, Error, Executor, Gradient, Hessian, IterState, Problem as ArgminProblem, Solver,
    State, TerminationReason, TerminationStatus, KV,
};
use argmin::solver::linesearch::condition::ArmijoCondition;
use argmin::solver::linesearch::BacktrackingLineSearch;
use argmin::solver::quasinewton::LBFGS;
use argmin::solver::trustregion::{Steihaug, TrustRegion};
use fabric_model::FabricParams;
use serde::{Deserialize, Serialize};
use std::sync::Mutex;

#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Method {
    /// L-BFGS (memory 7) with a backtracking (Armijo) line search.
    Lbfgs,
    /// Trust region with JᵀJ as the Hessian (Gauss–Newton), Steihaug's CG subproblem.
    GaussNewton,
}

/// Called after every evaluation with (evaluations so far, best total loss so far).
pub type OnEval<'a> = &'a (dyn Fn(usize, f64) + Sync);

/// The objective seen by argmin: unconstrained coordinates in, loss, gradient and JᵀJ out.
struct Problem<'a> {
    objective: &'a Objective,
    layout: &'a Layout,
    base: &'a FabricParams,
    base_gain: f64,
    on_eval: Option<OnEval<'a>>,
    state: &'a Mutex<Track>,
}

/// (coordinates, gradient, JᵀJ).
type Derivatives = (Vec<f64>, Vec<f64>, Vec<Vec<f64>>);

#[derive(Default)]
struct Track {
    evaluations: usize,
    best: Option<(f64, Vec<f64>, Terms)>,
    /// The last point whose gradient and JᵀJ were computed.
    derivs: Option<Derivatives>,
}

impl Problem<'_> {
    fn note(&self, u: &[f64], terms: Terms) {
        let mut t = self.state.lock().unwrap();
        t.evaluations += 1;
        // A non-finite loss (a start the renderer cannot evaluate) never stays best.
        let better = t
            .best
            .as_ref()
            .is_none_or(|b| terms.total < b.0 || (!b.0.is_finite() && terms.total.is_finite()));
        if better {
            t.best = Some((terms.total, u.to_vec(), terms));
        }
        let (n, best) = (t.evaluations, t.best.as_ref().map_or(f64::NAN, |b| b.0));
        drop(t);
        if let Some(f) = self.on_eval {
            f(n, best);
        }
    }

    fn derivatives(&self, u: &[f64]) -> std::result::Result<(Vec<f64>, Vec<Vec<f64>>), Error> {
        if let Some((pu, g, h)) = &self.state.lock().unwrap().derivs {
            if pu.as_slice() == u {
                return Ok((g.clone(), h.clone()));
            }
        }
        let (p, gain, chain) = apply(self.layout, self.base, self.base_gain, u);
        let ev = self
            .objective
            .evaluate(self.layout, &p, gain, true)
            .map_err(|e| Error::msg(e.to_string()))?;
        self.note(u, ev.terms);
        let jac = ev.jacobian.expect("asked for the Jacobian");
        let n = u.len();
        let mut g = vec![0.0; n];
        let mut h = vec![vec![0.0; n]; n];
        for (row, r) in jac.iter().zip(&ev.residuals) {
            let ju: Vec<f64> = row.iter().zip(&chain).map(|(a, c)| a * c).collect();
            for i in 0..n {
                if ju[i] == 0.0 {
                    continue;
                }
                g[i] += ju[i] * r;
                for j in 0..n {
                    h[i][j] += ju[i] * ju[j];
                }
            }
        }
        if g.iter().any(|v| !v.is_finite()) {
            return Err(Error::msg("the gradient is not finite"));
        }
        self.state.lock().unwrap().derivs = Some((u.to_vec(), g.clone(), h.clone()));
        Ok((g, h))
    }
}

impl CostFunction for Problem<'_> {
    type Param = Vec<f64>;
    type Output = f64;
    fn cost(&self, u: &Vec<f64>) -> std::result::Result<f64, Error> {
        if u.iter().any(|v| !v.is_finite()) {
            return Ok(f64::MAX);
        }
        let (p, gain, _) = apply(self.layout, self.base, self.base_gain, u);
        let ev = self
            .objective
            .evaluate(self.layout, &p, gain, false)
            .map_err(|e| Error::msg(e.to_string()))?;
        self.note(u, ev.terms);
        Ok(if ev.terms.total.is_finite() {
            ev.terms.total
        } else {
            f64::MAX
        })
    }
}

impl Gradient for Problem<'_> {
    type Param = Vec<f64>;
    type Gradient = Vec<f64>;
    fn gradient(&self, u: &Vec<f64>) -> std::result::Result<Vec<f64>, Error> {
        Ok(self.derivatives(u)?.0)
    }
}

impl Hessian for Problem<'_> {
    type Param = Vec<f64>;
    type Hessian = Vec<Vec<f64>>;
    fn hessian(&self, u: &Vec<f64>) -> std::result::Result<Vec<Vec<f64>>, Error> {
        Ok(self.derivatives(u)?.1)
    }
}

/// Gauss–Newton's trust region stops here: a radius below [`MIN_RADIUS`] (in the
/// unconstrained coordinates, where 1 is a large step), or a best loss that fell by less
/// than [`MIN_RELATIVE_GAIN`] over the last [`STALL_ITERATIONS`] iterations. argmin's
/// `TrustRegion` never stops on its own, and without this every fit ran its full budget
/// after the radius had collapsed. 0.1 % over 3 iterations (was 0.01 % over 4) ended the 20
/// held-out fits 0–6 iterations sooner at the same final losses (docs/results.md).
pub const MIN_RADIUS: f64 = 1e-3;
pub const MIN_RELATIVE_GAIN: f64 = 1e-3;
pub const STALL_ITERATIONS: usize = 3;

/// A solver with the early stop above.
struct EarlyStop<S> {
    inner: S,
    best: Vec<f64>,
    radius: f64,
}

impl<S> EarlyStop<S> {
    fn new(inner: S) -> Self {
        Self {
            inner,
            best: Vec::new(),
            radius: f64::INFINITY,
        }
    }
}

type GnState = IterState<Vec<f64>, Vec<f64>, (), Vec<Vec<f64>>, (), f64>;

impl<O, S: Solver<O, GnState>> Solver<O, GnState> for EarlyStop<S> {
    fn name(&self) -> &str {
        self.inner.name()
    }
    fn init(
        &mut self,
        problem: &mut ArgminProblem<O>,
        state: GnState,
    ) -> std::result::Result<(GnState, Option<KV>), Error> {
        self.inner.init(problem, state)
    }
    fn next_iter(
        &mut self,
        problem: &mut ArgminProblem<O>,
        state: GnState,
    ) -> std::result::Result<(GnState, Option<KV>), Error> {
        let (state, kv) = self.inner.next_iter(problem, state)?;
        // The radius the step was taken with; the next one is at most twice it.
        if let Some(r) = kv
            .as_ref()
            .and_then(|kv| kv.get("radius"))
            .and_then(|v| v.get_float())
        {
            self.radius = r;
        }
        self.best.push(state.get_best_cost().min(state.get_cost()));
        Ok((state, kv))
    }
    fn terminate(&mut self, _state: &GnState) -> TerminationStatus {
        if self.radius < MIN_RADIUS {
            return TerminationStatus::Terminated(TerminationReason::SolverConverged);
        }
        let n = self.best.len();
        if n > STALL_ITERATIONS {
            let (then, now) = (self.best[n - 1 - STALL_ITERATIONS], self.best[n - 1]);
            if then.is_finite() && then - now <= MIN_RELATIVE_GAIN * then.abs() {
                return TerminationStatus::Terminated(TerminationReason::SolverConverged);
            }
        }
        TerminationStatus::NotTerminated
    }
}

/// Where a refinement ended.
#[derive(Clone, Debug)]
pub struct Refined {
    pub params: FabricParams,
    pub gain: f64,
    pub terms: Terms,
    pub iterations: u64,
    pub evaluations: usize,
    /// Why the solver stopped before its iterations ran out (a render error, a non-finite
    /// gradient, a line search that could not descend), for the report.
    pub warnings: Vec<String>,
}

/// Refine `start` (with `gain`) over the layout's coordinates for at most `iterations`.
/// The best point evaluated is returned, whatever the solver's state when it stopped.
pub fn refine(
    objective: &Objective,
    layout: &Layout,
    start: &FabricParams,
    gain: f64,
    method: Method,
    iterations: u64,
    on_eval: Option<OnEval>,
) -> Result<Refined> {
    let u0 = crate::reparam::coordinates(layout, start, gain);
    let track = Mutex::new(Track::default());
    let problem = Problem {
        objective,
        layout,
        base: start,
        base_gain: gain,
        on_eval,
        state: &track,
    };
    let words = |e: Error| FitError::Optimiser(e.to_string());
    // Evaluate the start so that "best" is never worse than it.
    problem.cost(&u0).map_err(words)?;
    let mut warnings = Vec::new();
    let iters = if iterations == 0 || u0.is_empty() {
        0
    } else {
        let run = match method {
            Method::Lbfgs => {
                // Backtracking (Armijo) rather than Moré–Thuente: the sampled loss jumps where a
                // sample crosses a yarn boundary, and Moré–Thuente then stops on "not a descent
                // direction" with 2-3x the evaluations (docs/results.md).
                let ls = BacktrackingLineSearch::new(ArmijoCondition::new(1e-4).map_err(words)?)
                    .rho(0.5)
                    .map_err(words)?;
                let solver = LBFGS::new(ls, 7)
                    .with_tolerance_grad(1e-12)
                    .map_err(words)?
                    .with_tolerance_cost(1e-12)
                    .map_err(words)?;
                // No `.cost(...)` of the start here: L-BFGS would take it as the previous cost
                // too and stop at once on a zero cost change.
                Executor::new(problem, solver)
                    .configure(|s| s.param(u0.clone()).max_iters(iterations))
                    .run()
                    .map(|r| r.state().get_iter())
            }
            Method::GaussNewton => {
                let solver = TrustRegion::new(Steihaug::new().with_max_iters(2 * u0.len() as u64))
                    .with_radius(1.0)
                    .map_err(words)?
                    .with_max_radius(8.0)
                    .map_err(words)?;
                Executor::new(problem, EarlyStop::new(solver))
                    .configure(|s| s.param(u0.clone()).max_iters(iterations))
                    .run()
                    .map(|r| r.state().get_iter())
            }
        };
        // A solver that stops on an error (a line search that cannot descend, say) still
        // leaves its best point: keep it, and say why it stopped.
        run.unwrap_or_else(|e| {
            warnings.push(format!(
                "the {} refinement stopped early: {e}",
                method.name()
            ));
            iterations
        })
    };
    let t = track.into_inner().unwrap();
    let (_, u, terms) = t.best.expect("the start was evaluated");
    if !terms.total.is_finite() {
        return Err(FitError::Optimiser(
            "the loss is not finite anywhere the refinement looked".into(),
        ));
    }
    let (params, gain, _) = apply(layout, start, gain, &u);
    Ok(Refined {
        params,
        gain,
        terms,
        iterations: iters,
        evaluations: t.evaluations,
        warnings,
    })
}

/// `p` as it is, with only the overall gain refined (when `fit_gain`; else at gain 1): how
/// the truth check and the loss profiles evaluate a known answer.
pub fn refine_gain(objective: &Objective, p: &FabricParams, fit_gain: bool) -> Result<Refined> {
    let layout = Layout {
        free: Vec::new(),
        gain: fit_gain,
    };
    refine(objective, &layout, p, 1.0, Method::GaussNewton, 10, None)
}

impl Method {
    pub fn name(self) -> &'static str {
        match self {
            Method::Lbfgs => "L-BFGS",
            Method::GaussNewton => "Gauss–Newton",
        }
    }
}
