//! The `koala` command-line interface: a thin layer over koala-scenarios, koala-synth and
//! koala-localize. Only this package knows clap and the terminal.

mod cli;
mod commands;

use std::process::ExitCode;

use clap::Parser;

fn main() -> ExitCode {
    let cli = cli::Cli::parse();
    // The libraries never read the environment; the one switch that reaches them this way.
    if native_simd_off() {
        koala_synth::simd::force_baseline(true);
        koala_localize::force_baseline_simd(true);
    }
    match commands::run(cli) {
        Ok(()) => ExitCode::SUCCESS,
        Err(err) => {
            eprintln!("error: {}", message(&err));
            ExitCode::FAILURE
        }
    }
}

/// `KOALA_NATIVE_SIMD=off`: every AVX2 loop on its baseline copy (the same results).
fn native_simd_off() -> bool {
    koala_localize::baseline_simd_requested(std::env::var(koala_localize::NATIVE_SIMD_ENV).ok().as_deref())
}

/// The error and its causes, joined by `: `, each cause left out when the text so far already
/// says it (koala's error types name their source in their own message, so `{:#}` would
/// print it twice).
fn message(err: &anyhow::Error) -> String {
    let mut text = err.to_string();
    for cause in err.chain().skip(1) {
        let c = cause.to_string();
        if !text.contains(&c) {
            text.push_str(": ");
            text.push_str(&c);
        }
    }
    text
}
