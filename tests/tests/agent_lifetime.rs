//! `ddpg-agent train` on cells that age: the lifetime flags reach the plant's packs (the
//! side reactions, the cycle between episodes, the reward's price on lithium lost), the
//! full observation carries the degradation states, and a run lives through its cycles.

use battery_e2e::{finish, metrics, scratch_dir, spawn_train, succeeded, Server};
use std::path::Path;
use std::time::Duration;

#[test]
fn a_run_on_ageing_cells_prices_the_lithium_they_lose() {
    let server = Server::start(&[]);
    let dir = scratch_dir("agent-lifetime");
    let base = [
        "--endpoint",
        &server.endpoint,
        "--episodes",
        "8",
        "--cells",
        "2",
        "--dt",
        "120",
        "--seed",
        "3",
        "--obs",
        "full",
        "--degradation",
        "sei,plating",
        "--acceleration",
        "100",
    ];
    let run = |extra: &[&str], out: &Path| {
        let mut args = base.to_vec();
        args.extend_from_slice(extra);
        succeeded(&finish(spawn_train(&args, out), Duration::from_secs(180)))
    };
    let (free, priced) = (dir.join("free"), dir.join("priced"));
    run(&[], &free);
    run(&["--lithium-loss-weight-per-ah", "-1e3"], &priced);
    let config = std::fs::read_to_string(priced.join("config.toml")).unwrap();
    assert!(config.contains("[lifetime]"), "{config}");
    assert!(config.contains("on_reset = \"cycle\""), "{config}");
    let (header, a) = metrics(&free);
    let (_, b) = metrics(&priced);
    assert_eq!((a.len(), b.len()), (8, 8));
    let column = |name: &str| header.iter().position(|h| h == name).unwrap();
    let (ret, time) = (column("train_return"), column("train_charge_time_s"));
    // The first episode's actions are the same (same seed, no update yet): its return
    // differs by the price of the lithium it lost, and only by that.
    assert_eq!(a[0][time], b[0][time]);
    let (ra, rb): (f64, f64) = (a[0][ret].parse().unwrap(), b[0][ret].parse().unwrap());
    assert!(rb < ra, "priced {rb} against free {ra}");
}
