//! The `koopcert` command line: parses arguments, runs the pipeline, prints
//! progress and results. Every subcommand lives in its own module under `cmd/`.

use clap::{Parser, Subcommand};

mod cmd;
mod plots;
mod progress;
mod report;

/// koopcert: from data to verified controllers (Neural Koopman Lyapunov Control).
#[derive(Parser)]
#[command(name = "koopcert", version, about, long_about = None)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// List the built-in benchmark systems (n, m, T, X).
    Systems(cmd::systems::Args),
    /// Parse and validate a system spec file.
    CheckSpec(cmd::check_spec::Args),
    /// Simulate a system (open loop, or closed loop with --controller).
    Simulate(cmd::simulate::Args),
    /// Generate a data set of random-input trajectories as CSV.
    Data(cmd::data::Args),
    /// Train the Koopman model and the neural CLF.
    Train(cmd::train::Args),
    /// Verify the CLF conditions of a trained model and write a certificate.
    Verify(cmd::verify::Args),
    /// Re-check a certificate folder.
    Check(cmd::check::Args),
    /// The whole pipeline: data → train → CEGIS → certificate → controller.
    Run(cmd::run::Args),
    /// Write SMT-LIB query files for a model.
    Smt(cmd::smt::Args),
    /// Print the closed-form expressions of a model (egg-simplified).
    Audit(cmd::audit::Args),
    /// Emit a standalone Rust controller crate.
    Emit(cmd::emit::Args),
    /// Print Φ(x), V, ∇V, a, b, u and the true Ẇ at one state.
    Eval(cmd::eval::Args),
    /// Write a commented spec skeleton for a new system.
    New(cmd::new::Args),
    /// Benchmark the whole pipeline and the 1000-state closed loop, beside a baseline binary.
    BenchPipeline(cmd::bench_pipeline::Args),
    /// Benchmark the prover on fixed models (boxes, level, ROA, seconds), beside a baseline binary.
    BenchVerify(cmd::bench_verify::Args),
}

/// Exit status of a process ended by SIGPIPE (128 + 13), what `head` and
/// other readers of a pipe expect from a writer they stopped reading.
const EXIT_BROKEN_PIPE: i32 = 141;

/// `println!` panics when the reader of stdout has gone (`koopcert … | head`).
/// That is not a crash: end quietly with the SIGPIPE status. Only std's
/// message for a failed write to stdout is matched, so any other panic, a
/// solver pipe's included, still reports itself.
fn quiet_on_closed_stdout() {
    let default = std::panic::take_hook();
    std::panic::set_hook(Box::new(move |info| {
        let msg = info
            .payload()
            .downcast_ref::<String>()
            .map(String::as_str)
            .or_else(|| info.payload().downcast_ref::<&str>().copied())
            .unwrap_or("");
        if msg.starts_with("failed printing to stdout") && msg.contains("Broken pipe") {
            std::process::exit(EXIT_BROKEN_PIPE);
        }
        default(info);
    }));
}

fn main() {
    quiet_on_closed_stdout();
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Systems(a) => cmd::systems::run(a),
        Command::CheckSpec(a) => cmd::check_spec::run(a),
        Command::Simulate(a) => cmd::simulate::run(a),
        Command::Data(a) => cmd::data::run(a),
        Command::Train(a) => cmd::train::run(a),
        Command::Verify(a) => cmd::verify::run(a),
        Command::Check(a) => cmd::check::run(a),
        Command::Run(a) => cmd::run::run(a),
        Command::Smt(a) => cmd::smt::run(a),
        Command::Audit(a) => cmd::audit::run(a),
        Command::Emit(a) => cmd::emit::run(a),
        Command::Eval(a) => cmd::eval::run(a),
        Command::New(a) => cmd::new::run(a),
        Command::BenchPipeline(a) => cmd::bench_pipeline::run(a),
        Command::BenchVerify(a) => cmd::bench_verify::run(a),
    };
    if let Err(e) = result {
        eprintln!("error: {}", one_line(&e));
        std::process::exit(1);
    }
}

/// An error and its causes on one line, joined by `: `. A cause whose text
/// its error's message already ends with (`{path}: {source}` messages) is
/// not repeated.
fn one_line(e: &anyhow::Error) -> String {
    let mut msg = String::new();
    for cause in e.chain() {
        let text = cause.to_string();
        if msg.ends_with(&text) {
            continue;
        }
        if !msg.is_empty() {
            msg.push_str(": ");
        }
        msg.push_str(&text);
    }
    msg
}

#[cfg(test)]
mod tests {
    use super::one_line;

    #[test]
    fn a_cause_already_in_the_message_is_not_repeated() {
        let io = std::io::Error::new(std::io::ErrorKind::IsADirectory, "Is a directory");
        let e = koopcert_io::IoError::io("out/controller", io);
        let e = anyhow::Error::new(e);
        assert_eq!(one_line(&e), "out/controller: Is a directory");
        let e = anyhow::anyhow!("inner").context("outer");
        assert_eq!(one_line(&e), "outer: inner");
    }
}
