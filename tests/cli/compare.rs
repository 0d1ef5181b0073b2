//! `pqm compare`: runs overlaid, online learning against wall time.

use super::*;

/// `pqm compare` draws several runs' curves on one plot (figure 6) and
/// prints each series' mean and best success over the epochs it keeps; a
/// series of several seeds (listed, or a `--seeds` folder) is averaged.
#[test]
fn compare_overlays_runs_and_summarises_their_first_epochs() {
    let dir = tempfile::tempdir().unwrap();
    let header =
        "epoch,env_steps,opt_steps,success_rate,median_time_to_goal,value_loss,aimer_loss,wall_s";
    let write_run = |run: &std::path::Path, rates: &[f64]| {
        std::fs::create_dir_all(run).unwrap();
        let mut csv = format!("{header}\n");
        for (i, r) in rates.iter().enumerate() {
            csv.push_str(&format!("{},0,0,{r},50.0,1.0,1.0,1.0\n", i + 1));
        }
        std::fs::write(run.join("curve.csv"), csv).unwrap();
    };
    let (rates_a, rates_b) = ([0.1, 0.3, 0.9], [0.0, 0.0, 0.2]);
    write_run(&dir.path().join("a"), &rates_a);
    write_run(&dir.path().join("b"), &rates_b);
    // A folder as `pqm train --seeds 1,2` writes it (seed2 listed first on
    // purpose: the order on disk does not matter).
    write_run(&dir.path().join("seeds").join("seed2"), &rates_b);
    write_run(&dir.path().join("seeds").join("seed1"), &rates_a);
    let png = dir.path().join("fig6.png");
    let path = |name: &str| dir.path().join(name).display().to_string();
    let out = ok(&[
        "compare",
        "--run",
        &format!("a={}", path("a")),
        "--run",
        &format!("b={}", path("b")),
        "--run",
        &format!("listed={},{}", path("a"), path("b")),
        "--run",
        &format!("folder={}", path("seeds")),
        "--epochs",
        "2",
        "--out",
        png.to_str().unwrap(),
    ]);
    // The first two epochs only: a's 0.9 is cut.
    assert!(out.contains("a 1 2 0.200 0.000 0.30"), "{out}");
    assert!(out.contains("b 1 2 0.000 0.000 0.00"), "{out}");
    // Two seeds with means 0.2 and 0.0: 0.1 +- 0.1.
    assert!(out.contains("listed 2 2 0.100 0.100 0.30"), "{out}");
    assert!(out.contains("folder 2 2 0.100 0.100 0.30"), "{out}");
    assert!(is_png(&png));
    let err = fails(&[
        "compare",
        "--run",
        "nolabel",
        "--out",
        png.to_str().unwrap(),
    ]);
    assert!(err.contains("LABEL=RUN_DIR"), "{err}");
    let err = fails(&[
        "compare",
        "--run",
        &format!("x={},", path("a")),
        "--out",
        png.to_str().unwrap(),
    ]);
    assert!(err.contains("LABEL=RUN_DIR"), "{err}");
    let err = fails(&[
        "compare",
        "--run",
        "x=/nonexistent",
        "--out",
        png.to_str().unwrap(),
    ]);
    assert!(err.contains("/nonexistent/curve.csv"), "{err}");
}

/// `pqm compare --x wall` draws epochs at their wall times beside online
/// learning read from a simulator's episode CSV (success over the last
/// --window test episodes), and says when each first reaches --reach.
#[test]
fn compare_draws_online_learning_against_wall_time() {
    let dir = tempfile::tempdir().unwrap();
    let run = dir.path().join("scratch");
    std::fs::create_dir_all(&run).unwrap();
    std::fs::write(
        run.join("curve.csv"),
        "epoch,env_steps,opt_steps,success_rate,median_time_to_goal,value_loss,aimer_loss,wall_s\n\
         1,0,0,0.1,50.0,1.0,1.0,80.0\n2,0,0,0.9,50.0,1.0,1.0,160.0\n",
    )
    .unwrap();
    // fetch_sim's stats_file: training episodes between the test ones;
    // test outcomes 0, 1, 1, 1 at 12, 22, 32, 42 s (the first episode at 2 s).
    let mut csv = String::from("episode,test,success,final_distance,steps,wall_s,ended_s\n");
    let rows = [
        (0, 1, 2),
        (1, 0, 12),
        (0, 0, 15),
        (1, 1, 22),
        (0, 0, 25),
        (1, 1, 32),
        (0, 1, 35),
        (1, 1, 42),
    ];
    for (i, (test, success, wall)) in rows.iter().enumerate() {
        csv.push_str(&format!("{i},{test},{success},0.1,50,0.1,{wall}\n"));
    }
    let stats = dir.path().join("episodes.csv");
    std::fs::write(&stats, &csv).unwrap();
    let png = dir.path().join("live.png");
    let out = ok(&[
        "compare",
        "--x",
        "wall",
        "--run",
        &format!("scratch={}", run.display()),
        "--online",
        &format!("online={}", stats.display()),
        "--window",
        "2",
        "--reach",
        "0.8",
        "--out",
        png.to_str().unwrap(),
    ]);
    // Windows of two test episodes: 0.5 at 20 s, 1.0 at 30 and 40 s.
    assert!(
        out.contains("online online 3 test-windows best 1.00 over 40 s"),
        "{out}"
    );
    assert!(out.contains("online reaches 0.80 at 30 s"), "{out}");
    assert!(out.contains("scratch reaches 0.80 at 160 s"), "{out}");
    assert!(is_png(&png));
    // Against epochs, --reach names the epoch.
    let out = ok(&[
        "compare",
        "--run",
        &format!("scratch={}", run.display()),
        "--reach",
        "0.5",
        "--out",
        png.to_str().unwrap(),
    ]);
    assert!(out.contains("scratch reaches 0.50 at epoch 2"), "{out}");
    let online = format!("online={}", stats.display());
    let err = fails(&[
        "compare",
        "--online",
        &online,
        "--out",
        png.to_str().unwrap(),
    ]);
    assert!(err.contains("add --x wall"), "{err}");
    let wall = |online: &str, window: &str| {
        fails(&[
            "compare",
            "--x",
            "wall",
            "--online",
            online,
            "--window",
            window,
            "--out",
            png.to_str().unwrap(),
        ])
    };
    let err = wall(&online, "5");
    assert!(
        err.contains("4 test episodes, fewer than --window 5"),
        "{err}"
    );
    let bad = dir.path().join("bad.csv");
    std::fs::write(&bad, "episode,success,ended_s\n1,1,0.5\n").unwrap();
    let err = wall(&format!("x={}", bad.display()), "1");
    assert!(err.contains("no `test` column"), "{err}");
    std::fs::write(&bad, "episode,test,success,ended_s\n1,1,yes,0.5\n").unwrap();
    let err = wall(&format!("x={}", bad.display()), "1");
    assert!(err.contains("line 2: `success` is not a number"), "{err}");
}
