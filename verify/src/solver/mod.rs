//! External SMT solvers: query families, runs with our own watchdog, outcomes as data.
//!
//! * [`run`]: locating `z3`, `cvc5`, `yices-smt2`, `dreal` (PATH or
//!   `$KOOPCERT_Z3` …), version detection, running a query file under a
//!   wall-clock watchdog that kills the process group, parallel jobs, and
//!   parsing answers into [`SolverOutcome`]s. A model becomes a
//!   counterexample only through [`recheck_model`] (the caller's f64 check).
//! * [`session`]: the interactive path through smtlib-lowlevel's `Driver`
//!   (commands built in code), on top of our own watched backend.
//! * [`queries`]: the falsification query over all of R (dReal syntax with δ
//!   stated and shared terms as macros, and cvc5 syntax with tanh through exp).
//! * [`dreal`]: δ below the proved margins, and dReal's answer judged
//!   (`unsat` proves, a δ-box point is re-checked before it is a counterexample).
//! * [`ground`] (the default) and [`lemmas`] (`quantified`): per leaf box,
//!   the lemmas whose `unsat` answers together re-prove the box; [`quantized`]
//!   re-evaluates a box with short numbers for the ground lemmas;
//!   [`certify`] refines boxes that the lemmas cannot prove, writes the files
//!   into a certificate folder or streams the lemmas to the solver
//!   ([`certify::recheck_leaves`]), and checks that the boxes tile X.
//! * [`stream`]: many ground boxes through one solver process (`push`/`pop`
//!   per box, an echo marker after each), strict about the answers.
//!
//! # Soundness of the per-box lemma files (quantified format)
//!
//! Fix a leaf box `B` and the condition graph (nodes `v_0, …, v_m` stored
//! children first). The file states, for every node `v` reachable from the
//! proved roots, an interval `I_v = [l_v, h_v]` with exact rational (f64)
//! end points, namely the outward-rounded natural interval extension over
//! `B` (the same arithmetic as the built-in prover). It contains one query per node:
//!
//! * **arithmetic node** `v = op(c, d)` (`+ − × ÷`, negation, integer power,
//!   `abs`, `sqrt` through `s ≥ 0 ∧ s² = c`): hypotheses `c ∈ I_c`, `d ∈ I_d`
//!   (constants are written as their exact values), negated goal
//!   `¬(l_v ≤ op(c, d) ≤ h_v)`. `unsat` means: for all reals in the child
//!   intervals the node lies in `I_v`. This is a closed statement of real
//!   arithmetic, decided exactly by the solver.
//! * **tanh / exp node** `v = f(c)` with `f` uninterpreted (`f_tanh`, `f_exp`):
//!   hypotheses `c ∈ I_c`; the range fact (T0) `−1 < f(c) < 1` (tanh) or
//!   `f(c) > 0` (exp); the end-point facts `f(p_lo) ≥ l_v`, `f(p_hi) ≤ h_v`
//!   with rational `p_lo ≤ l_c`, `p_hi ≥ h_c`; and the two monotonicity
//!   instances `p_lo ≤ c ⇒ f(p_lo) ≤ f(c)`, `c ≤ p_hi ⇒ f(c) ≤ f(p_hi)`.
//!   `unsat` of `¬(l_v ≤ f(c) ≤ h_v)` shows that these hypotheses imply the
//!   interval. The hypotheses are true of the real tanh/exp: (T0) and
//!   monotonicity (M) are textbook facts (`tanh' = 1 − tanh² > 0`,
//!   `exp' = exp > 0`); the end-point facts are checked by their own queries.
//! * **end-point fact** `tanh(p) ≥ q` (or `≤`, or for exp): with `x = 2p`
//!   (exact in f64) and `tanh(p) = 1 − 2/(e^{x} + 1)` (identity (T1)), the
//!   query constrains `e = exp(x)` only by the written-down Taylor facts:
//!   for `y ≥ 0` and any `n ≥ 0`, with `T_n(y) = Σ_{k≤n} y^k/k!` and
//!   `R_n(y) = y^{n+1}/(n+1)!`,
//!   - (E1) `T_n(y) ≤ exp(y)` (all terms of the series are ≥ 0);
//!   - (E2) `exp(y)·(1 − R_n(y)) ≤ T_n(y)` (Lagrange: `exp(y) = T_n(y) +
//!     exp(ξ) R_n(y)` with `0 ≤ ξ ≤ y`, and `exp(ξ) ≤ exp(y)`);
//!   - (E3) `exp(−y)·exp(y) = 1` and `exp(−y) > 0` (for `x < 0`, `f = exp(|x|)`).
//!
//!   The negated goal `¬(1 − 2/(e+1) ≥ q)` being `unsat` under (E1)–(E3)
//!   proves the fact. All numbers are exact decimals; nothing is rounded.
//! * **condition**: `r ∈ I_r ⇒ r < 0` for each proved root (`−V`, and `a` or
//!   `a² − ū²s`); for a box inside the excluded ball, `x ∈ B ⇒ ‖x‖² < r²`.
//!
//! By induction over the nodes in id order (children first), every node's
//! real value over `B` lies in its interval, so each proved root is `< 0` on
//! `B`. Which boxes must be covered (the leaves tile X) is checked by
//! [`certify::check_tiling`]. Only `unsat` counts; `sat`, `unknown`,
//! `delta-sat`, a timeout, a crash, an `(error …)` anywhere in a file, or
//! output that does not parse leave the box not re-checked.
//!
//! ## Affine-form lemmas (leaves the prover proved by affine arithmetic)
//!
//! Natural intervals overestimate `a = ∇V·AΦ(x)` by orders of magnitude, so
//! most leaves of a trained model are proved by [`crate::affine`]. For such
//! a root the file re-proves the prover's affine forms instead of intervals
//! ([`lemmas::box_lemmas_mixed`] picks, per root, intervals if they prove it,
//! else affine forms; a box where neither does is bisected at most
//! [`certify::MAX_REFINE_CAP`] levels, else counted as not written).
//! Write `m_i ± r_i` for the centre/radius of the box in `x_i`
//! ([`crate::affine::centre_radius`]) and `ε_i = (x_i − m_i)/r_i`. Each node
//! `v` has the prover's form `L_v(ε) = c_v + Σ g_{v,i} ε_i` and error `e_v`
//! ([`crate::affine::node_forms`], exact f64 constants printed exactly);
//! the claim (A_v) is: for every `x ∈ B`, `|v(x) − L_v(ε(x))| ≤ e_v`.
//! The file declares `eps_i ∈ [−1, 1]` and noise symbols `h0, h1`:
//!
//! * (ε) one ground check per variable, `m_i − r_i ≤ lo_i` and `hi_i ≤ m_i + r_i`,
//!   so `ε(x) ∈ [−1, 1]ⁿ` on `B`; a variable node is `m_i + r_i ε_i` exactly
//!   (`e = 0`), a constant is its value.
//! * **linear node** (`+ −` negation, `×` by a constant): hypotheses
//!   `h_a ∈ [−e_a, e_a]` (the child's value is `L_a(ε) + h_a` by (A_a)); negated
//!   goal `|op(L_a + h_a, L_b + h_b) − L_v| > e_v`, written with its coefficients per symbol
//!   as ground terms. `unsat` over all `ε ∈ [−1,1]ⁿ` and noises proves (A_v).
//! * **product** `v = a·b` (or `a²`): with `p = y_a − c_a`, `q = y_b − c_b`,
//!   `y_a y_b = c_a c_b + c_a q + c_b p + pq` (ring identity). Checks: (R)
//!   `|Σ g_{a,i} ε_i + h_a| ≤ r_a` (linear), likewise `r_b`; (N) for all
//!   `|p| ≤ r_a, |q| ≤ r_b`: `pq ∈ [−r_a r_b, r_a r_b]` (`p² ∈ [0, r_a²]` for a
//!   square; a two-variable nonlinear check); and the node lemma: for all
//!   noises and all `w` in that range, `|c_a c_b + c_a q + c_b p + w − L_v| ≤ e_v`
//!   (linear). Instantiating `w = pq` gives (A_v).
//! * **abs** (only when the child's range excludes 0, else the form fell back):
//!   `ite` form of `|y|`, otherwise as above.
//! * **tanh** `v = tanh(a)`, `R = [c_a − r_a, c_a + r_a]` (outward rounded), the
//!   prover's `α ± δ` and `fc ∋ tanh(c_a)` ([`crate::affine::tanh_step`]):
//!   - (D) a check: for `s ∈ R` and `u = f_tanh(s)` with the range fact (T0),
//!     the monotonicity instances (M) towards the end points of `R` and the
//!     end-point facts `tanh(R.lo) ≥ t_lo`, `tanh(R.hi) ≤ t_hi` (each proved by
//!     its own Taylor query, E1–E3): `1 − u² ∈ [α − δ, α + δ]`. Since
//!     `tanh' = 1 − tanh²` (textbook), this shows `tanh' ∈ [α − δ, α + δ]` on `R`;
//!   - (MVT, **assumed textbook fact**, instantiated once per node): for `y ∈ R`,
//!     `|tanh(y) − tanh(c_a) − α(y − c_a)| ≤ δ|y − c_a|` — the mean-value theorem
//!     `tanh(y) − tanh(c_a) = tanh'(ξ)(y − c_a)` with `ξ ∈ R` and (D);
//!   - the point facts `fc.lo ≤ tanh(c_a) ≤ fc.hi` (Taylor queries);
//!   - node lemma: under these (and `h_a`), `|f_tanh(L_a + h_a) − L_v| ≤ e_v`
//!     (linear in the UF terms). `unsat` proves (A_v) for the real tanh.
//! * **condition**: `|h| ≤ e_r ⇒ L_r(ε) + h < 0` for the root `r`.
//!
//! Induction over nodes (children first) gives (A_v) for every node, so the
//! root is `< 0` on `B`. A node whose form fell back to `mid ± rad` (division,
//! sqrt, |x| across 0, non-finite) has no affine lemma: the box is refined or
//! not written, never counted as proved. Facts assumed and not checked by the
//! solver: (T0), (M), `tanh' = 1 − tanh²`, the mean-value theorem, (E1)–(E3).
//!
//! sin and cos have no lemma form yet (they are not monotone on a box); a
//! box whose proved roots depend on them is reported as not re-checkable.
//! The CLF conditions (built along the lifted model) contain only tanh.
//!
//! # Ground lemma format (the default, [`ground`])
//!
//! The same argument (intervals or affine forms per node, children first),
//! with every universally quantified lemma above replaced by a *closed*
//! formula of rational arithmetic that implies it, so the solver decides it
//! by exact evaluation instead of a search. A box's file defines each
//! stated number once (`define-fun` of an exact literal: `l<id>`/`u<id>` a
//! node's interval, `c<id>`, `g<id>_<j>`, `e<id>` its affine form `L = c + Σ
//! g_j ε_j` with error `e`) and asserts, per section (facts, interval steps,
//! affine steps, conditions), `(not (and C_1 … C_k))`: `unsat` means every
//! `C_i` is true. The conjuncts:
//!
//! * **interval step** `v = op(a, b)` with stated `[l_a, u_a]`, `[l_b, u_b]`,
//!   `[l_v, u_v]`: `+`: `l_v ≤ l_a + l_b ∧ u_a + u_b ≤ u_v`; `−`, negation
//!   likewise; `×`: `l_v ≤ p ≤ u_v` for the four corner products `p` (a
//!   bilinear function on a rectangle takes its extremes at the corners; by
//!   a constant κ: `[κ l_a, κ u_a]` ordered by the sign of κ); `÷`: the
//!   divisor's interval excludes 0, then corners (monotone in each argument);
//!   powers, `|x|`, `sqrt`: the end points (monotone pieces), with the case
//!   (the sign of the argument's interval) a conjunct too; **tanh/exp**:
//!   end-point facts `f(p_lo) ≥ l_v`, `f(p_hi) ≤ u_v` at `p_lo ≤ l_a`,
//!   `p_hi ≥ u_a` (monotonicity M; beyond ±40 the range fact T0, `l_v ≤ −1`
//!   or `1 ≤ u_v`).
//! * **affine step** `v = op(a, b)` with stated forms: the deviation
//!   `value − L_v = A0 + Σ_j D_j ε_j + (noise) + w` is written with ground
//!   `A0`, `D_j` from the operands' stated numbers (ring identities), and the
//!   conjunct is `|A0| + Σ|D_j| + (noise bounds) ≤ e_v` — the supremum of
//!   `|A0 + Σ D_j ε_j + h|` over `ε ∈ [−1,1]ⁿ`, `|h| ≤ (noise bounds)` (triangle
//!   inequality, S1) — or, with a product term `w ∈ [wl, wh]`, `A0 + S + wh ≤
//!   e_v ∧ −e_v ≤ A0 − S + wl`. Products: `y_a y_b = c_a c_b + c_a q + c_b p +
//!   pq`, `|pq| ≤ r_a r_b` with `r = Σ|g| + e` (S2); squares `p² ∈ [0, r²]`;
//!   `|x|` with the sign of `c ± r` as a conjunct; **tanh**: the range
//!   `[c_a − r_a, c_a + r_a] ⊆ R`, the derivative enclosure (D) as `α − δ ≤ 1 −
//!   t² ≤ α + δ` at the end points `t ∈ {t_lo, t_hi}` of `tanh(R)` (facts; the
//!   minimum of `t²` is 0 or the nearer end by the sign case) and the MVT
//!   instance as `fc_hi − c_v + S ≤ e_v ∧ −e_v ≤ fc_lo − c_v − S` with `S = Σ|α
//!   g_aj − g_vj| + |α| e_a + δ r_a` and `tanh(c_a) ∈ [fc_lo, fc_hi]` (facts).
//!   A node with linear steps only between stated ones (a `+`, `−`,
//!   negation or multiplication by a constant whose result feeds only other
//!   linear steps) states nothing: its form is defined *exactly* from its
//!   operands (`c = c_a + c_b`, `g_j = g_aj + g_bj`, `e = e_a + e_b`; `κ c_a`,
//!   `κ g_aj`, `|κ| e_a`), which is the linear rule with no rounding.
//! * **end-point fact** `tanh(p) ≥ q` (or `≤`, or exp): `|x| = x0 + y` (`x = 2p`,
//!   both equalities are conjuncts) with `x0` a multiple of 2^-10 and
//!   `0 ≤ y < 2^-10`; `exp(|x|) = exp(x0)·exp(y)` (E4, the functional
//!   equation), each factor in `[T_n, T_n/(1 − R_n)]` (E1, E2, with `R_n < 1`
//!   a conjunct), `exp(x) = G` or `1/G` (E3), and `1 − 2/(E + 1)`
//!   increasing in `E > −1` (T1): the conjunct states `q ≤` (or `≥`) that
//!   bound, evaluated exactly (`tq_k`, `tt_k` are macros for `z^k/k!` and
//!   `Σ_{i≤k} z^i/i!`).
//! * **conditions**: `u_r < 0` (interval) or `c_r + Σ|g_rj| + e_r < 0` (affine);
//!   `ε` boxes: `m_i − r_i ≤ lo_i ∧ hi_i ≤ m_i + r_i`; a box in the excluded
//!   ball: `Σ max(lo_i², hi_i²) < r²`.
//!
//! Assumed and not checked by the solver, besides (T0), (M), `tanh' = 1 −
//! tanh²`, the MVT and (E1)–(E3) as for the quantified format: the corner
//! and end-point rules of interval arithmetic, (S1), (S2) and (E4) — the
//! elementary facts that the quantified format had the solver prove box by
//! box. Division appears only by a stated nonzero number or after a conjunct
//! that makes the divisor nonzero, so SMT-LIB's total `/` never matters.
//!
//! The stated numbers are the box's intervals and affine forms evaluated
//! again by the prover's steps with every number rounded to 32 bits
//! ([`quantized`]; outward for interval ends and error terms, to nearest
//! with the difference added to `e` for centres and coefficients; tanh over
//! the rounded range); where these no longer prove a root the prover's own
//! numbers are stated, and where neither does the box is bisected. Whatever
//! they are, they are only claims: a wrong number makes its conjunct false
//! and the box `sat` (tests tamper with a coefficient, an error term, two
//! interval ends, and use a wrong CLF's own forms).
//!
//! Streaming ([`stream`]): a solver process gets the prelude once and then
//! per box `(push 1)`, the box's body, `(pop 1)`, `(echo "<nonce> <k>")`. Its
//! answers count only if it exits with code 0, every marker arrives in order
//! with exactly the box's answers before it, nothing else is printed, and no
//! `(error …)` appears anywhere; otherwise every box of the batch is run
//! again on its own under the file rules. A watchdog kills the process when
//! a box takes longer than the per-box timeout.

pub mod certify;
pub mod dreal;
pub mod ground;
pub mod lemmas;
pub mod quantized;
pub mod queries;
pub mod recheck;
pub mod run;
pub mod session;
pub mod sexpr;
pub mod stream;

pub use run::{
    recheck_model, Model, ModelValue, RunReport, Solver, SolverError, SolverKind, SolverOutcome,
};

/// Outcome of requiring a solver in tests: `Ok(solver)`, or `Err(reason)`
/// to skip. With `KOOPCERT_REQUIRE_SOLVERS=1` set, a missing solver panics
/// (so CI fails instead of skipping) for z3 and cvc5; yices and dReal stay optional.
pub fn solver_for_tests(kind: SolverKind) -> Result<Solver, String> {
    match Solver::detect(kind) {
        Ok(s) => Ok(s),
        Err(e) => {
            let required = std::env::var("KOOPCERT_REQUIRE_SOLVERS").is_ok_and(|v| v == "1");
            if required && matches!(kind, SolverKind::Z3 | SolverKind::Cvc5) {
                panic!("KOOPCERT_REQUIRE_SOLVERS=1 but {e}");
            }
            Err(format!("skipping: {e}"))
        }
    }
}
