//! The real `ddpg-agent` as the agent's end-to-end tests run it: a command that must
//! succeed (its stdout), one that must fail (its stderr, which never holds a libtorch
//! backtrace), and `eval`'s JSON line. Each test file uses its own share of these.
#![allow(dead_code)]

pub mod events;

use battery_e2e::binary;
use std::path::Path;
use std::process::{Command, Output};

/// `ddpg-agent ARGS`, run to its end.
pub fn run_agent(args: &[&str]) -> Output {
    Command::new(binary("ddpg-agent"))
        .args(args)
        .env("OPENBLAS_NUM_THREADS", "1")
        .output()
        .expect("run ddpg-agent")
}

/// The stdout of `ddpg-agent ARGS`, which must succeed.
pub fn agent(args: &[&str]) -> String {
    let out = run_agent(args);
    assert!(
        out.status.success(),
        "ddpg-agent {args:?} failed:\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8(out.stdout).unwrap()
}

/// The stderr of `ddpg-agent ARGS`, which must fail with an error of its own: no libtorch
/// backtrace ("Exception raised from ...", "frame #0: ...") and no panic.
pub fn agent_fails(args: &[&str]) -> String {
    let out = run_agent(args);
    assert!(!out.status.success(), "ddpg-agent {args:?} should fail");
    let err = String::from_utf8_lossy(&out.stderr).into_owned();
    for trace in ["frame #", "Exception raised from", "panicked at"] {
        assert!(
            !err.contains(trace),
            "ddpg-agent {args:?}: {trace:?} in\n{err}"
        );
    }
    err
}

/// The arguments of `ddpg-agent eval` of `checkpoint` with `extra` flags.
fn eval_args<'a>(endpoint: &'a str, checkpoint: &'a Path, extra: &[&'a str]) -> Vec<&'a str> {
    let mut args = vec![
        "eval",
        "--endpoint",
        endpoint,
        "--checkpoint",
        checkpoint.to_str().unwrap(),
    ];
    args.extend(extra);
    args
}

/// `ddpg-agent eval` of `checkpoint` with `extra` flags; its JSON line.
pub fn eval(endpoint: &str, checkpoint: &Path, extra: &[&str]) -> String {
    agent(&eval_args(endpoint, checkpoint, extra))
}

/// The stderr of `ddpg-agent eval` of `checkpoint` with `extra` flags, which must fail
/// (see [`agent_fails`]).
pub fn eval_fails(endpoint: &str, checkpoint: &Path, extra: &[&str]) -> String {
    agent_fails(&eval_args(endpoint, checkpoint, extra))
}

/// [`eval`]'s line as JSON.
pub fn eval_json(endpoint: &str, checkpoint: &Path, extra: &[&str]) -> serde_json::Value {
    serde_json::from_str(eval(endpoint, checkpoint, extra).trim()).unwrap()
}
