//! System specs: TOML files with symbolic dynamics, parsed into the IR.
//!
//! # Schema (full reference with examples: `docs/spec-format.md`)
//!
//! ```toml
//! name   = "pendulum"                  # required, a slug: letters, digits, '_', '-' (≤ 64 bytes)
//! states = ["theta", "omega"]          # required, n ≥ 1 distinct identifiers
//! inputs = ["u"]                       # required, m ≥ 1 distinct identifiers
//! T      = 0.005                       # required, sample time > 0
//! f      = ["omega", "-(m*g/l)*sin(theta)"]   # n expressions over states and params
//! g      = [["0", "1"]]                # m columns; g[i] (n expressions) multiplies input i
//!                                      # f and g: both or neither (neither = a data-only system)
//! data   = "logs.csv"                  # optional, training data CSV (relative to the spec file)
//! x_lb   = [-1, -1]                    # state box X (n numbers, x_lb < x_ub, 0 ∈ X); a data-only
//! x_ub   = [1, 1]                      # spec may leave X out: then it is the data's range
//! u_lb   = [-2]                        # required, input box U for data (m numbers, u_lb ≤ u_ub)
//! u_ub   = [2]
//! u_bar  = 2.0                         # optional, certified bound ‖u‖₂ ≤ ū; default min |U bound|
//! r      = 0.1                         # optional, excluded ball radius; default min(0.1, X's smallest half-width / 10)
//! closed_loop_horizon = 20.0          # optional, seconds of the run report's closed-loop runs; default 4000 T
//!
//! [params]                             # optional: name = number | "expression over other params"
//! m = 0.15
//! n = "sqrt(mu / a^3)"
//!
//! [network]   # lifted_dim, encoder_hidden, encoder_zero_bias, decoder_hidden,
//!             # clf ("quadratic" | "mlp"), clf_hidden, clf_rows, clf_gamma,
//!             # clf_origin ("free" | "riccati"), riccati_weights ("sampled" | "bryson"),
//!             # input_affine (bool: z⁺ = K_d z + Σ (B_i z + c_i) u_i)
//! [loss]      # alpha1, alpha2, alpha3, alpha4, eta, gamma4, dyn_steps (S-step L_dyn),
//!             # dyn_weight ("uniform" | "relative"), alpha_pred (decoded prediction loss)
//! [training]  # epochs, batch_size, learning_rate, ridge, trajectories, horizon, data_seed, train_seed
//! ```
//!
//! Expressions use the infix syntax of [`symbolic::parse::parse_expr`]; an
//! entry may also be a plain TOML number. Parameters are evaluated in f64
//! (in dependency order) and enter f and g as constants. Inputs may not
//! appear in f or g (the system is control-affine: the coefficient of input
//! i is the column `g[i]`). Unknown keys, wrong types, wrong lengths and bad
//! expressions are errors that name the origin, the line and column in the
//! TOML text, and the field (`f[1]`, `g[0][1]`, `network.clf_rows`; indices
//! are 0-based).
//!
//! After parsing, the load-time checks (`checks`, rules in
//! `docs/spec-format.md`) refuse plants no CLF about the origin can make
//! sense of (f(0) ≠ 0, a division by 0 or `sqrt` of a negative in X, an
//! input acting on nothing, a frozen state, ū beyond U) and collect
//! warnings in [`SystemSpec::warnings`].
//!
//! # Data-only systems
//!
//! A spec without `f` and `g` describes a plant known only through logged
//! data: [`SystemSpec::plant`] is `None`, and everything that needs the plant
//! asks for it through [`SystemSpec::require_plant`], which says plainly that
//! it is not available. Its data come from the `data` key (resolved against
//! the spec file's folder and checked to be readable by [`SystemSpec::from_file`]
//! and [`load`]) or from the command line ([`SystemSpec::data_source`] refuses
//! a data-only spec with neither). It may leave out X; then
//! [`SystemSpec::box_from_data`] takes X from the data's range. The Riccati CLF
//! origin term needs the plant, so a data-only spec defaults to
//! `clf_origin = "free"` (noted in [`SystemSpec::settings_notes`]) and refuses an
//! explicit `"riccati"`; so does a spec whose linearisation at 0 is not
//! stabilisable (with a warning that says so).
//!
//! # Layout
//!
//! This file holds the spec's types and [`SystemSpec::from_toml_str`], which
//! reads the top-level keys in order through the section readers: `system`
//! (parameters, f and g, the data key, T, X, U, ū, r), `settings` (the
//! presets and the `[network]`, `[loss]`, `[training]` tables), `reader`
//! (typed, positioned reads of the TOML tree), `checks` (the load-time
//! checks) and `builtin` (the embedded benchmark specs).

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use symbolic::model::SystemSummary;
use symbolic::plant::PlantIr;
use toml::de::DeTable;

mod builtin;
mod checks;
mod reader;
mod settings;
mod system;
pub use builtin::{builtin, builtin_names, builtin_source};
pub use checks::SpecWarning;
pub use settings::{
    ClfKind, ClfOrigin, LossWeights, NetworkSettings, Preset, RiccatiWeights, TrainingSettings,
};
pub use symbolic::plant::OperatingPoint;

use reader::{line_col, Reader};

use crate::learn::riccati;

/// The spec's `data` key.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct DataKey {
    /// The path as written in the spec.
    pub written: String,
    /// The path to read: `written` resolved against the spec file's folder
    /// when the spec was loaded from a file ([`SystemSpec::from_file`],
    /// [`load`]), else `written` as it is.
    pub path: PathBuf,
    /// 1-based line of the value in the TOML text.
    pub line: usize,
    /// 1-based column of the value in the TOML text.
    pub column: usize,
}

/// Where the training data of a run come from ([`SystemSpec::data_source`]).
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum DataSource {
    /// Generated from the plant (`frontend::data::generate`).
    Generate,
    /// Read from a CSV file given on the command line (`--data`).
    Cli(PathBuf),
    /// Read from the CSV file of the spec's `data` key.
    SpecKey(PathBuf),
}

impl DataSource {
    /// The file to read, if the data are not generated.
    pub fn path(&self) -> Option<&Path> {
        match self {
            DataSource::Generate => None,
            DataSource::Cli(p) | DataSource::SpecKey(p) => Some(p),
        }
    }

    /// Where the data come from, in words.
    pub fn describe(&self) -> String {
        match self {
            DataSource::Generate => "generated from the spec's plant".into(),
            DataSource::Cli(p) => format!("read from {} (--data)", p.display()),
            DataSource::SpecKey(p) => format!("read from {} (the spec's `data` key)", p.display()),
        }
    }
}

/// A parsed system spec: `ẋ = f(x) + Σ_i g_i(x) u_i`, or a data-only system
/// whose plant is known only through logged data (`plant` is `None`).
#[derive(Clone, Debug)]
pub struct SystemSpec {
    /// System name.
    pub name: String,
    /// State names (n of them).
    pub states: Vec<String>,
    /// Input names (m of them).
    pub inputs: Vec<String>,
    /// Parameter values (substituted as constants into f and g).
    pub params: BTreeMap<String, f64>,
    /// The plant `f`, `g` as IR over the states `x_0..x_{n-1}`; `None` for a
    /// data-only spec (no `f` and `g`: the plant is known only through
    /// logged data). Ask with [`SystemSpec::require_plant`] where it is needed.
    pub plant: Option<PlantIr>,
    /// The operating point (`x_eq`, `u_eq`) the spec's f, g, X and U are
    /// written around; `plant`, X and U here are in the deviations from it.
    /// `None` when the spec gives neither key (the origin).
    pub operating_point: Option<OperatingPoint>,
    /// The `data` key: a training data CSV, if the spec names one.
    pub data: Option<DataKey>,
    /// Sample time T.
    pub t: f64,
    /// State box X lower corner (empty while [`SystemSpec::x_from_data`] has
    /// not been filled in by [`SystemSpec::box_from_data`]).
    pub x_lb: Vec<f64>,
    /// State box X upper corner (see `x_lb`).
    pub x_ub: Vec<f64>,
    /// The spec leaves out `x_lb` and `x_ub` (data-only specs only): X is the
    /// data's range, set by [`SystemSpec::box_from_data`].
    pub x_from_data: bool,
    /// Input box U used to excite the plant for data, lower corner.
    pub u_lb: Vec<f64>,
    /// Input box U upper corner.
    pub u_ub: Vec<f64>,
    /// Certified input bound ū (‖u‖₂ ≤ ū).
    pub u_bar: f64,
    /// Radius r of the excluded ball around the origin.
    pub r: f64,
    /// The spec leaves out `r`: it is the default, 0.1 or a tenth of X's
    /// smallest half-width when that is less (set again by
    /// [`SystemSpec::box_from_data`] when X comes from the data).
    pub r_defaulted: bool,
    /// Closed-loop horizon in seconds for the run report
    /// (`closed_loop_horizon`, default 4000 T: 20 s at T = 0.005).
    pub closed_loop_horizon: f64,
    /// The preset that filled the keys the spec does not give.
    pub preset: Preset,
    /// Settings that differ from the preset for a reason the parser found
    /// (e.g. `clf_origin` free for a data-only spec), one sentence each;
    /// printed by [`SystemSpec::settings_report`].
    pub settings_notes: Vec<String>,
    /// Networks.
    pub network: NetworkSettings,
    /// Loss weights.
    pub loss: LossWeights,
    /// Training settings.
    pub training: TrainingSettings,
    /// The TOML text the spec came from.
    pub source: String,
    /// Where it came from (a path or `builtin:NAME`).
    pub origin: String,
    /// Findings of the load-time checks that do not refuse the spec (a
    /// denominator interval arithmetic cannot keep away from 0, a state no
    /// input reaches, ...; `docs/spec-format.md`, "Load-time checks").
    pub warnings: Vec<SpecWarning>,
}

/// Errors from reading a spec. Every message names the origin (file path or
/// `builtin:NAME`), and, where there is one, the line and column (1-based)
/// in the TOML text and the field.
#[derive(Debug, thiserror::Error)]
pub enum SpecError {
    /// Something needs the plant (f and g), which a data-only spec does not give.
    #[error("{origin}: {what} needs the plant's dynamics f and g, which this spec does not give: it is a data-only system, known only through its logged data")]
    NoPlant {
        /// File path or `builtin:NAME`.
        origin: String,
        /// What needed the plant, e.g. `the closed-loop certificate`.
        what: String,
    },
    /// The file could not be read.
    #[error("{path}: cannot read: {error}")]
    Io {
        /// The path.
        path: String,
        /// The I/O error.
        error: std::io::Error,
    },
    /// [`load`] got something that is neither a built-in name nor a readable file.
    #[error("'{name}' is neither a built-in system ({}) nor a readable file: {error}", builtin_names().join(", "))]
    NotFound {
        /// What was asked for.
        name: String,
        /// The I/O error from trying it as a path.
        error: std::io::Error,
    },
    /// The text is not valid TOML.
    #[error("{origin}: line {line}, column {column}: malformed TOML: {message}")]
    Syntax {
        /// File path or `builtin:NAME`.
        origin: String,
        /// 1-based line.
        line: usize,
        /// 1-based column.
        column: usize,
        /// The TOML parser's message (one line).
        message: String,
    },
    /// A field is missing, unknown, of the wrong type or length, or has a bad value or expression.
    #[error("{origin}: line {line}, column {column}: field `{field}`: {message}")]
    Field {
        /// File path or `builtin:NAME`.
        origin: String,
        /// 1-based line.
        line: usize,
        /// 1-based column.
        column: usize,
        /// The field, e.g. `f[1]`, `x_lb`, `network.clf_rows`.
        field: String,
        /// What is wrong.
        message: String,
    },
}

const TOP_KEYS: [&str; 23] = [
    "name",
    "data",
    "preset",
    "states",
    "inputs",
    "params",
    "defs",
    "f",
    "g",
    "T",
    "x_lb",
    "x_ub",
    "u_lb",
    "u_ub",
    "u_bar",
    "x_eq",
    "u_eq",
    "r",
    "closed_loop_horizon",
    "network",
    "loss",
    "training",
    "description",
];

impl SystemSpec {
    /// Parse a spec from TOML text. `origin` (a path or `builtin:NAME`) is
    /// used in error messages and stored in [`SystemSpec::origin`]. No file
    /// is touched: the `data` key is kept as written ([`SystemSpec::from_file`]
    /// and [`load`] resolve and check it).
    pub fn from_toml_str(src: &str, origin: &str) -> Result<SystemSpec, SpecError> {
        let doc = DeTable::parse(src).map_err(|e| {
            let (line, column) = line_col(src, e.span().map_or(0, |s| s.start));
            let message = e
                .message()
                .trim()
                .lines()
                .map(str::trim)
                .collect::<Vec<_>>()
                .join("; ");
            SpecError::Syntax {
                origin: origin.to_string(),
                line,
                column,
                message,
            }
        })?;
        let rd = Reader { src, origin };
        let root_span = doc.span();
        let root = doc.get_ref();
        rd.check_keys(root, &TOP_KEYS, "")?;

        let name_v = rd.require(root, &root_span, "name")?;
        let name = rd.string(name_v, "name")?.to_string();
        symbolic::names::check_system_name(&name)
            .map_err(|e| rd.err(name_v.span().start, "name", e.to_string()))?;
        if let Some(d) = Reader::get(root, "description") {
            rd.string(d, "description")?;
        }
        let states_v = rd.require(root, &root_span, "states")?;
        let states = rd.names(states_v, "states", &[])?;
        let inputs = rd.names(rd.require(root, &root_span, "inputs")?, "inputs", &states)?;
        let (n, m) = (states.len(), inputs.len());
        let params = system::read_params(&rd, root, &states, &inputs)?;
        let has_f_g = Reader::get(root, "f").is_some() && Reader::get(root, "g").is_some();
        let operating_point = system::read_operating_point(&rd, root, (n, m), &params, has_f_g)?;
        let (plant, mut sites) = system::read_plant(
            &rd,
            root,
            states_v,
            &states,
            &inputs,
            &params,
            operating_point.as_ref(),
        )?;
        let data = system::read_data_key(&rd, root)?;
        let has_plant = plant.is_some();
        let system::Bounds {
            t,
            x_lb,
            x_ub,
            x_from_data,
            u_lb,
            u_ub,
            u_bar,
            r,
            r_defaulted,
            closed_loop_horizon,
        } = system::read_bounds(
            &rd,
            root,
            &root_span,
            (n, m),
            has_plant,
            &mut sites,
            (&params, operating_point.as_ref()),
        )?;

        let preset = match Reader::get(root, "preset") {
            None => Preset::Koopcert,
            Some(v) => rd.choice(
                v,
                "preset",
                &[Preset::Koopcert, Preset::Paper].map(|p| (p.name(), p)),
            )?,
        };

        let (network, settings_notes) = settings::read_network(&rd, root, preset, n, has_plant)?;
        let loss = settings::read_loss(&rd, root, preset, n, has_plant)?;
        let training = settings::read_training(&rd, root, preset)?;

        let mut spec = SystemSpec {
            preset,
            settings_notes,
            name,
            states,
            inputs,
            params,
            plant,
            operating_point,
            data,
            t,
            x_lb,
            x_ub,
            x_from_data,
            u_lb,
            u_ub,
            u_bar,
            r,
            r_defaulted,
            closed_loop_horizon,
            network,
            loss,
            training,
            source: src.to_string(),
            origin: origin.to_string(),
            warnings: Vec::new(),
        };
        spec.warnings = checks::check(&spec, &sites, &rd)?;
        spec.check_riccati_origin(&rd, root)?;
        Ok(spec)
    }

    /// The Riccati origin term needs a stabilisable linearisation at 0
    /// (checked here, after f(0) = 0, so that a run does not stop at its
    /// training step). Without one, the preset's `"riccati"` becomes
    /// `"free"` with a note, an explicit `"riccati"` is an error at the key,
    /// and either way a warning says that no linear feedback stabilises the
    /// origin.
    fn check_riccati_origin(
        &mut self,
        rd: &Reader<'_>,
        root: &toml::de::DeTable<'_>,
    ) -> Result<(), SpecError> {
        let Some(plant) = &self.plant else {
            return Ok(());
        };
        // the learner's own scaled linearisation and Riccati equation
        let (a, b) = riccati::scaled_linearisation(&plant.linearisation(), &self.state_scale());
        if riccati::bryson_care(&a, &b, self.u_bar).is_ok() {
            return Ok(());
        }
        // a similarity transform of A: the same eigenvalues as the plant's
        let eig: Vec<String> = a
            .complex_eigenvalues()
            .iter()
            .map(|l| {
                if l.im.abs() <= 1e-12 * (1.0 + l.re.abs()) {
                    format!("{:.4}", l.re)
                } else {
                    format!("{:.4}{:+.4}i", l.re, l.im)
                }
            })
            .collect();
        let why = format!(
            "the linearisation at the origin (A = ∂f/∂x(0) with eigenvalues {}, B = G(0)) is not \
             stabilisable: a mode with Re λ ≥ 0 is not reached by the inputs",
            eig.join(", ")
        );
        let explicit = Reader::get(root, "network")
            .and_then(|tv| tv.get_ref().as_table())
            .and_then(|tab| tab.get("clf_origin"))
            .map(|v| v.span().start);
        let (at, field) = match explicit {
            Some(at) => (at, "network.clf_origin"),
            None => (Reader::get(root, "f").map_or(0, |v| v.span().start), "f"),
        };
        if self.network.clf_origin == ClfOrigin::Riccati {
            if explicit.is_some() {
                return Err(rd.err(
                    at,
                    field,
                    format!("\"riccati\" needs a stabilisable linearisation: {why}; use \"free\""),
                ));
            }
            self.network.clf_origin = ClfOrigin::Free;
            self.settings_notes.push(format!(
                "clf_origin free, not the {} preset's \"riccati\": the plant's linearisation at 0 \
                 is not stabilisable, so there is no Riccati term to start from",
                self.preset.name()
            ));
        }
        self.warnings.push(checks::warning(
            rd,
            at,
            field,
            format!(
                "{why}, so no linear feedback stabilises 0 and a smooth CLF with Sontag's formula \
                 may not exist (Brockett's condition); expect counterexamples near the origin, or \
                 give an input that acts on that mode"
            ),
        ));
        Ok(())
    }

    /// Read and parse a spec file; the path is the origin in error messages.
    /// The `data` key is resolved against the file's folder and must name a
    /// readable file.
    pub fn from_file(path: &Path) -> Result<SystemSpec, SpecError> {
        let origin = path.display().to_string();
        let src = std::fs::read_to_string(path).map_err(|error| SpecError::Io {
            path: origin.clone(),
            error,
        })?;
        let mut spec = Self::from_toml_str(&src, &origin)?;
        spec.resolve_data(path)?;
        Ok(spec)
    }

    /// Resolve the `data` key against the folder of the spec file at
    /// `spec_path` and check that it names a readable file (an error names
    /// the spec file, the line, the column and the field `data`).
    fn resolve_data(&mut self, spec_path: &Path) -> Result<(), SpecError> {
        let Some(key) = &mut self.data else {
            return Ok(());
        };
        let written = Path::new(&key.written);
        let resolved = if written.is_absolute() {
            written.to_path_buf()
        } else {
            match spec_path.parent() {
                Some(dir) if !dir.as_os_str().is_empty() => dir.join(written),
                _ => written.to_path_buf(),
            }
        };
        let problem = match std::fs::metadata(&resolved) {
            Err(e) => Some(e.to_string()),
            Ok(md) if !md.is_file() => Some("not a regular file".to_string()),
            Ok(_) => std::fs::File::open(&resolved).err().map(|e| e.to_string()),
        };
        if let Some(why) = problem {
            let place = if resolved.as_path() == written {
                String::new()
            } else {
                format!(
                    " (resolved against the spec file's folder: {})",
                    resolved.display()
                )
            };
            return Err(SpecError::Field {
                origin: self.origin.clone(),
                line: key.line,
                column: key.column,
                field: "data".into(),
                message: format!("cannot read the data file '{}'{place}: {why}", key.written),
            });
        }
        key.path = resolved;
        Ok(())
    }

    /// True if the spec gives the plant (f and g).
    pub fn has_plant(&self) -> bool {
        self.plant.is_some()
    }

    /// The plant's f and g as IR, or [`SpecError::NoPlant`] naming `what`
    /// needed it (e.g. `"the closed-loop certificate"`) for a data-only spec.
    pub fn require_plant(&self, what: &str) -> Result<&PlantIr, SpecError> {
        self.plant.as_ref().ok_or_else(|| SpecError::NoPlant {
            origin: self.origin.clone(),
            what: what.to_string(),
        })
    }

    /// Where the training data come from: `cli` (a `--data` file) wins over
    /// the spec's `data` key; without either, data are generated from the
    /// plant. A data-only spec with neither is refused (field `f`, naming
    /// both ways to give the data).
    pub fn data_source(&self, cli: Option<&Path>) -> Result<DataSource, SpecError> {
        if let Some(p) = cli {
            return Ok(DataSource::Cli(p.to_path_buf()));
        }
        if let Some(k) = &self.data {
            return Ok(DataSource::SpecKey(k.path.clone()));
        }
        if self.plant.is_some() {
            return Ok(DataSource::Generate);
        }
        Err(SpecError::Field {
            origin: self.origin.clone(),
            line: 1,
            column: 1,
            field: "f".into(),
            message: "missing, and no data are given: a spec without f and g (a data-only \
                      system) is learned from its logged data, so give them with \
                      `data = \"file.csv\"` in the spec or --data FILE (or write f and g)"
                .into(),
        })
    }

    /// For a spec that leaves out X ([`SystemSpec::x_from_data`]): set X to
    /// the data's range, per state `[min(min_k x_k, 0), max(max_k x_k, 0)]`
    /// (the per-state minimum and maximum over every state of `data`,
    /// enlarged so that 0 ∈ X), and return the warning to print, which
    /// gives the box. A state that is 0 throughout the data gives an empty
    /// side and is refused. Specs that give X are left as they are (`None`).
    pub fn box_from_data(
        &mut self,
        data: &crate::data::Dataset,
    ) -> Result<Option<String>, SpecError> {
        if !self.x_from_data || !self.x_lb.is_empty() {
            return Ok(None);
        }
        let n = self.n();
        let no_box = |message: String| SpecError::Field {
            origin: self.origin.clone(),
            line: 1,
            column: 1,
            field: "x_lb".into(),
            message,
        };
        if data.n != n {
            return Err(no_box(format!(
                "not given, and the data have n = {} states, not {n}: X cannot be taken from them",
                data.n
            )));
        }
        let (lb, ub) = data.state_range().ok_or_else(|| {
            no_box("not given, and the data have no states to take X from".into())
        })?;
        let lb: Vec<f64> = lb.iter().map(|v| v.min(0.0)).collect();
        let ub: Vec<f64> = ub.iter().map(|v| v.max(0.0)).collect();
        if let Some(i) = (0..n).find(|&i| lb[i] >= ub[i]) {
            return Err(no_box(format!(
                "not given, and state '{}' is 0 throughout the data, so its side of X would be \
                 empty: give x_lb and x_ub",
                self.states[i]
            )));
        }
        let shown: Vec<String> = lb
            .iter()
            .zip(&ub)
            .map(|(l, u)| format!("[{l}, {u}]"))
            .collect();
        if self.r_defaulted {
            self.r = system::default_r(&lb, &ub);
        }
        self.x_lb = lb;
        self.x_ub = ub;
        Ok(Some(format!(
            "{}: warning: x_lb, x_ub not given: X is taken from the data's range (per-state \
             min and max of {} logged states, enlarged to contain 0): X = {}",
            self.origin,
            data.trajectories
                .iter()
                .map(|t| t.states.len())
                .sum::<usize>(),
            shown.join(" × ")
        )))
    }

    /// The learner's per-state scale `1 / max(|x_lb|, |x_ub|)` (1 where that
    /// bound is 0 or not finite): the scaled states `x̃ = s ⊙ x` lie in
    /// [−1, 1], so badly scaled units (SI maglev) stay well posed.
    pub fn state_scale(&self) -> Vec<f64> {
        self.x_lb
            .iter()
            .zip(&self.x_ub)
            .map(|(l, u)| {
                let b = l.abs().max(u.abs());
                if b > 0.0 && b.is_finite() {
                    1.0 / b
                } else {
                    1.0
                }
            })
            .collect()
    }

    /// State dimension n.
    pub fn n(&self) -> usize {
        self.states.len()
    }

    /// Input dimension m.
    pub fn m(&self) -> usize {
        self.inputs.len()
    }

    /// One line naming the operating point the spec is written around and
    /// saying that the tool works in the deviations from it (`None` without
    /// `x_eq` and `u_eq`).
    pub fn operating_point_line(&self) -> Option<String> {
        self.operating_point.as_ref().map(|op| {
            format!(
                "operating point x_eq = {:?}, u_eq = {:?}: X, U, f and g, and every state and \
                 input the tool reads or writes (data, model, certificate, crate, report), are \
                 deviations from it",
                op.x_eq, op.u_eq
            )
        })
    }

    /// The settings in force, one line per table, for the start of a run
    /// (keys the spec does not give come from [`SystemSpec::preset`]).
    pub fn settings_report(&self) -> String {
        let nw = &self.network;
        let l = &self.loss;
        let t = &self.training;
        format!(
            "settings (preset {}; keys in the spec win):\n  \
             network: N = {}, encoder {:?}{}, decoder {:?}, clf {} {:?} rows {} gamma {}, clf_origin {}, input_affine {}\n  \
             loss: alpha = ({}, {}, {}, {}), alpha_level {}{}, eta {}, gamma4 {}, dyn_steps {}, dyn_weight {}{}\n  \
             training: epochs {}, batch {}, lr {}, ridge {}, {} trajectories x {} steps, data_seed {}, train_seed {}",
            self.preset.name(),
            nw.lifted_dim,
            nw.encoder_hidden,
            if nw.encoder_zero_bias { " zero-bias" } else { "" },
            nw.decoder_hidden,
            nw.clf_kind.name(),
            nw.clf_hidden,
            nw.clf_rows,
            nw.clf_gamma,
            match nw.clf_origin {
                ClfOrigin::Riccati => format!("riccati, riccati_weights {}", nw.riccati_weights.name()),
                ClfOrigin::Free => "free".to_string(),
            },
            nw.input_affine,
            l.recons,
            l.dynamics,
            l.lyap,
            l.roa,
            l.level,
            if l.plant > 0.0 {
                format!(", alpha_plant {}", l.plant)
            } else {
                String::new()
            },
            l.eta,
            l.gamma4,
            l.dyn_steps,
            if l.dyn_relative { "relative" } else { "uniform" },
            match l.lyap_in_level {
                Some(true) => ", lyap_region level",
                Some(false) => ", lyap_region all",
                None => "",
            },
            t.epochs,
            t.batch_size,
            t.learning_rate,
            t.ridge,
            t.trajectories,
            t.horizon,
            t.data_seed,
            t.train_seed,
        ) + &self
            .settings_notes
            .iter()
            .map(|note| format!("\n  note: {note}"))
            .collect::<String>()
    }

    /// What `model.json` records of the system (including the full spec text).
    pub fn summary(&self) -> SystemSummary {
        SystemSummary {
            name: self.name.clone(),
            states: self.states.clone(),
            inputs: self.inputs.clone(),
            t: self.t,
            x_lb: self.x_lb.clone(),
            x_ub: self.x_ub.clone(),
            u_bar: self.u_bar,
            r: self.r,
            spec_toml: self.source.clone(),
        }
    }

    /// `f[i]` printed in infix over the state names (`None`: data-only spec).
    pub fn f_infix(&self) -> Option<Vec<String>> {
        let p = self.plant.as_ref()?;
        Some(p.f.iter().map(|&id| p.graph.to_infix(id)).collect())
    }

    /// `g[i][j]` printed in infix over the state names (`None`: data-only spec).
    pub fn g_infix(&self) -> Option<Vec<Vec<String>>> {
        let p = self.plant.as_ref()?;
        Some(
            p.g.iter()
                .map(|c| c.iter().map(|&id| p.graph.to_infix(id)).collect())
                .collect(),
        )
    }
}

/// A built-in system by name, otherwise the spec file at that path.
pub fn load(name_or_path: &str) -> Result<SystemSpec, SpecError> {
    if let Some(s) = builtin(name_or_path) {
        return Ok(s);
    }
    let path = Path::new(name_or_path);
    match std::fs::read_to_string(path) {
        Ok(src) => {
            let mut spec = SystemSpec::from_toml_str(&src, name_or_path)?;
            spec.resolve_data(path)?;
            Ok(spec)
        }
        Err(error) => Err(SpecError::NotFound {
            name: name_or_path.to_string(),
            error,
        }),
    }
}
