//! `flock train`, `flock eval` and `flock experiment` as a user runs them.

mod support;

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn flock(args: &[&str], cwd: &Path) -> Output {
    Command::new(support::flock()).args(args).current_dir(cwd).output().expect("run flock")
}

fn ok(args: &[&str], cwd: &Path) -> String {
    let out = flock(args, cwd);
    assert!(out.status.success(), "flock {args:?} failed: {}", String::from_utf8_lossy(&out.stderr));
    String::from_utf8(out.stdout).unwrap()
}

fn fresh_dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("flock-cli-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

#[test]
fn train_leaves_a_run_folder_that_eval_and_rollout_can_use() {
    let dir = fresh_dir("train");
    let out = ok(
        &[
            "train",
            "--in-process",
            "--method",
            "cacer-dp",
            "--episodes",
            "4",
            "--out",
            "run",
            "--checkpoint-every",
            "2",
        ],
        &dir,
    );
    assert!(out.contains("G_Ave"), "{out}");
    let run = dir.join("run");
    for f in ["policy.safetensors", "checkpoint.safetensors", "curve.csv", "config.toml", "summary.json"] {
        assert!(run.join(f).exists(), "{f} missing");
    }
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(run.join("summary.json")).unwrap()).unwrap();
    assert_eq!(summary["episodes"], 4);
    assert!(summary["eval"]["g_ave"].as_f64().unwrap() <= 0.0);
    let curve = std::fs::read_to_string(run.join("curve.csv")).unwrap();
    assert_eq!(curve.lines().count(), 2, "{curve}");
    // One test episode flown with the policy (leader + 1 follower, 120 steps), and the figures.
    let flight = std::fs::read_to_string(run.join("flight.csv")).unwrap();
    assert_eq!(flight.lines().count(), 1 + 2 * 120);
    for (name, w, h) in [
        ("figure4-training-curves", 1000, 420),
        ("figure5-trajectories", 1000, 800),
        ("figure6-station-keeping", 1000, 990),
    ] {
        let (pw, ph, var) = support::png_stats(&run.join(format!("{name}.png")));
        assert_eq!((pw, ph), (w, h), "{name}");
        assert!(var > 100.0, "{name} looks blank (grey variance {var})");
        let svg = std::fs::read_to_string(run.join(format!("{name}.svg"))).unwrap();
        assert!(svg.starts_with("<svg") && svg.contains("Figure"), "{name}");
    }
    // flock plot draws them again from the folder, elsewhere.
    let again = ok(&["plot", run.to_str().unwrap(), "--out", "replot"], &dir);
    assert_eq!(again.lines().count(), 6, "{again}");
    assert!(dir.join("replot/figure6-station-keeping.png").exists());
    let bad = flock(&["plot", dir.to_str().unwrap()], &dir);
    assert!(!bad.status.success() && String::from_utf8_lossy(&bad.stderr).contains("none of curve.csv"));

    let policy = run.join("policy.safetensors");
    let eval = ok(&["eval", "--policy", policy.to_str().unwrap(), "--episodes", "3"], &dir);
    assert!(eval.contains("G_Ave") && eval.contains("Var"), "{eval}");
    let csv = ok(&["rollout", "--policy", policy.to_str().unwrap(), "--steps", "5"], &dir);
    assert_eq!(csv.lines().count(), 1 + 5 * 2);

    // A finished run folder is not overwritten.
    let again = flock(&["train", "--in-process", "--episodes", "2", "--out", "run"], &dir);
    assert!(!again.status.success());
    assert!(String::from_utf8_lossy(&again.stderr).contains("already holds"));

    // Resume extends the budget in the same folder.
    let ck = run.join("checkpoint.safetensors");
    let out = ok(&["train", "--in-process", "--resume", ck.to_str().unwrap(), "--episodes", "6"], &dir);
    assert!(out.contains("G_Ave"));
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(run.join("summary.json")).unwrap()).unwrap();
    assert_eq!(summary["episodes"], 6);
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn train_refuses_bad_input_and_writes_nothing() {
    let dir = fresh_dir("bad");
    std::fs::write(dir.join("batch0.toml"), "[learner]\nbatch = 0\n").unwrap();
    std::fs::write(dir.join("cap.toml"), "[learner]\ncapacity = 10\n").unwrap();
    std::fs::write(dir.join("lambda.toml"), "[learner]\nlambda = -0.5\n").unwrap();
    let cases: [(&[&str], &str); 5] = [
        (&["train", "--method", "cacer-x", "--out", "r"], "cacer-x"),
        (&["train", "--method", "imitation", "--out", "r"], "nothing to train"),
        (&["train", "--config", "batch0.toml", "--out", "r"], "learner.batch"),
        (&["train", "--config", "cap.toml", "--out", "r"], "learner.capacity"),
        (&["train", "--config", "lambda.toml", "--out", "r"], "learner.lambda"),
    ];
    for (args, needle) in cases {
        let out = flock(args, &dir);
        assert_eq!(out.status.code(), Some(2), "{args:?}");
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(err.contains(needle), "{args:?}: {err}");
        assert!(!dir.join("r").exists(), "{args:?} created a run folder");
        assert!(!dir.join("runs").exists(), "{args:?} created a run folder");
    }
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn eval_refuses_a_policy_of_another_shape_or_a_damaged_file() {
    use rand::SeedableRng;
    let dir = fresh_dir("policy");
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
    // A valid policy file, but for 5 inputs: not a flock follower actor.
    let mlp = nn::Mlp::new(nn::MlpSpec::cacla(5, nn::Activation::Tanh), &mut rng);
    let file = nn::PolicyFile { mlp, input_scale: vec![1.0; 5], metadata: Default::default() };
    file.save(&dir.join("five.safetensors")).unwrap();
    let out = flock(&["eval", "--policy", "five.safetensors"], &dir);
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("inputs"), "{}", String::from_utf8_lossy(&out.stderr));
    // Truncated.
    let mlp = nn::Mlp::new(nn::MlpSpec::deep(6, nn::Activation::Tanh), &mut rng);
    let good = nn::PolicyFile { mlp, input_scale: nn::spec_input_scale(), metadata: Default::default() };
    let bytes = good.to_bytes().unwrap();
    std::fs::write(dir.join("cut.safetensors"), &bytes[..bytes.len() - 100]).unwrap();
    let out = flock(&["eval", "--policy", "cut.safetensors"], &dir);
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("cut.safetensors"));
    // The untruncated one works.
    std::fs::write(dir.join("good.safetensors"), &bytes).unwrap();
    ok(&["eval", "--policy", "good.safetensors", "--episodes", "2"], &dir);
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn imitation_eval_needs_no_file_and_is_reproducible() {
    let dir = fresh_dir("imitation");
    let a = ok(&["eval", "--policy", "imitation"], &dir);
    let b = ok(&["eval", "--policy", "imitation"], &dir);
    assert_eq!(a, b);
    assert!(a.contains("G_Ave"));
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn experiment_table2_runs_a_tiny_budget() {
    let dir = fresh_dir("table2");
    let out = ok(
        &[
            "experiment",
            "table2",
            "--episodes",
            "3",
            "--seeds",
            "2",
            "--methods",
            "cacla,cacer,imitation",
            "--out",
            "t",
        ],
        &dir,
    );
    for needle in ["CACLA", "CACER", "Imitation", "paper G_Ave", "Budget"] {
        assert!(out.contains(needle), "table lacks {needle}: {out}");
    }
    let results = std::fs::read_to_string(dir.join("t/results.csv")).unwrap();
    // 2 seeds x 2 learning methods + imitation once.
    assert_eq!(results.lines().count(), 1 + 5, "{results}");
    assert!(dir.join("t/curves.csv").exists() && dir.join("t/table2.md").exists());
    for ext in ["png", "svg"] {
        assert!(dir.join(format!("t/figure4-training-curves.{ext}")).exists());
    }
    // The same command again reads the finished jobs back instead of training them again.
    let args =
        ["experiment", "table2", "--episodes", "3", "--seeds", "2", "--methods", "cacla,cacer,imitation", "--out", "t"];
    let again = flock(&args, &dir);
    assert!(again.status.success());
    let err = String::from_utf8_lossy(&again.stderr);
    assert_eq!(err.matches("finished in an earlier run").count(), 4, "{err}");
    assert_eq!(std::fs::read_to_string(dir.join("t/results.csv")).unwrap(), results);
    // Another configuration into the same folder is refused.
    std::fs::write(dir.join("other.toml"), "[learner]\nbatch = 16\n").unwrap();
    let mut other = args.to_vec();
    other.extend(["--config", "other.toml"]);
    let o = flock(&other, &dir);
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("another configuration"));
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn experiment_readings_scores_every_shipped_reading_beside_the_paper() {
    let dir = fresh_dir("readings");
    let readings = support::workspace_dir().join("configs/readings");
    let out = ok(&["experiment", "readings", "--dir", readings.to_str().unwrap(), "--out", "r"], &dir);
    for needle in ["paper, Table 2", "-65.61", "2892.08", "`spec`", "`eta-psi-0.1-rad-s`", "(closest)", "zero-roll"] {
        assert!(out.contains(needle), "table lacks {needle}: {out}");
    }
    let csv = std::fs::read_to_string(dir.join("r/readings.csv")).unwrap();
    let files = std::fs::read_dir(&readings)
        .unwrap()
        .filter(|e| e.as_ref().unwrap().path().extension().is_some_and(|x| x == "toml"))
        .count();
    assert_eq!(csv.lines().count(), 1 + files, "{csv}");
    // SPEC.md's row is the project's default environment: flock eval gives the same figure.
    let spec = csv.lines().find(|l| l.starts_with("spec,")).unwrap();
    let g: f64 = spec.split(',').nth(1).unwrap().parse().unwrap();
    let eval = ok(&["eval", "--policy", "imitation"], &dir);
    assert!(eval.contains(&format!("{g:.3}")), "readings say {g}, eval says {eval}");
    // A folder without readings is a clear error.
    let empty = dir.join("empty");
    std::fs::create_dir_all(&empty).unwrap();
    let o = flock(&["experiment", "readings", "--dir", empty.to_str().unwrap()], &dir);
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("no reading"), "{}", String::from_utf8_lossy(&o.stderr));
    std::fs::remove_dir_all(&dir).unwrap();
}

/// Every cause of an error is printed once: the message of each layer, then its cause.
#[test]
fn errors_print_each_cause_once() {
    let dir = fresh_dir("causes");
    let once = |args: &[&str], cause: &str| {
        let out = flock(args, &dir);
        assert_eq!(out.status.code(), Some(2), "{args:?}");
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(err.matches(cause).count(), 1, "{args:?}: {cause:?} not printed exactly once in: {err}");
    };
    once(&["train", "--resume", "missing.safetensors"], "No such file or directory");
    std::fs::write(dir.join("short.safetensors"), b"abc").unwrap();
    once(&["eval", "--policy", "short.safetensors"], "shorter than the 8-byte header");
    once(&["train", "--config", "absent.toml", "--in-process"], "No such file or directory");
    std::fs::remove_dir_all(&dir).unwrap();
}

/// SPEC-FLOCK.md's switch on, for the one-plane tests.
fn one_plane_config(dir: &Path) -> PathBuf {
    let p = dir.join("plane.toml");
    std::fs::write(&p, "[flock]\nsame_altitude = true\n").unwrap();
    p
}

#[test]
fn experiment_flock_tabulates_every_row_at_every_size_and_resumes() {
    let dir = fresh_dir("flock-experiment");
    let args = [
        "experiment",
        "flock",
        "--followers",
        "3,1",
        "--seeds",
        "1",
        "--methods",
        "ddpg",
        "--train-followers",
        "2",
        "--episodes",
        "8",
        "--single-episodes",
        "4",
        "--test-episodes",
        "2",
        "--jobs",
        "2",
        "--out",
        "flock",
    ];
    let table = ok(&args, &dir);
    // Imitation, blind, blind + rule, the learned flock and it + rule, at N = 1 and N = 3.
    let rows: Vec<&str> = table.lines().filter(|l| l.starts_with("| 1 |") || l.starts_with("| 3 |")).collect();
    assert_eq!(rows.len(), 10, "{table}");
    assert!(
        table.contains("blind + separation rule (DDPG)")
            && table.contains("learned flock (DDPG)")
            && table.contains("learned flock + separation rule (DDPG)"),
        "{table}"
    );
    let run = dir.join("flock");
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(run.join("summary.json")).unwrap()).unwrap();
    let rows = summary["summary"].as_array().unwrap();
    assert_eq!(rows.len(), 10);
    for r in rows {
        for key in ["in_band", "g_ave", "collisions", "los", "min_separation_worst", "min_separation_mean"] {
            assert!(r[key].is_number(), "{key} missing in {r}");
        }
    }
    for fig in ["trajectories-8.png", "min-separation-8.png", "against-n.png"] {
        let (w, h, var) = support::png_stats(&run.join(fig));
        assert!(w > 100 && h > 100 && var > 0.0, "{fig} is blank");
    }
    // The flock policy records its layout; the blind one is SPEC.md's.
    let learned = nn::PolicyFile::load(&run.join("train/flock-ddpg-seed0/policy.safetensors")).unwrap();
    assert_eq!(learned.metadata["observation"], "z1..z6 + 4 neighbour slots");
    assert_eq!(learned.mlp.spec().inputs(), 26);
    let blind = nn::PolicyFile::load(&run.join("train/single-ddpg-seed0/policy.safetensors")).unwrap();
    assert_eq!(blind.metadata["observation"], "z1..z6");
    // The same --out again trains and scores nothing and prints the same table.
    let out = flock(&args, &dir);
    assert!(out.status.success());
    assert_eq!(String::from_utf8(out.stdout).unwrap(), table);
    let log = String::from_utf8_lossy(&out.stderr);
    assert!(!log.contains("N=1 seed"), "scored again: {log}");
}

#[test]
fn one_plane_eval_reports_the_separation_and_refuses_a_layout_that_does_not_fit() {
    let dir = fresh_dir("one-plane-eval");
    let plane = one_plane_config(&dir);
    let plane = plane.to_str().unwrap();
    ok(&["train", "--in-process", "--method", "ddpg", "--episodes", "4", "--out", "blind"], &dir);
    let policy = dir.join("blind/policy.safetensors");
    let policy = policy.to_str().unwrap();
    // A policy of SPEC.md's 6 inputs is refused in one plane, with the way to fly it blind.
    let out = flock(&["eval", "--policy", policy, "--config", plane, "--episodes", "1"], &dir);
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("blind:") && err.contains("z1..z6"), "{err}");
    // Flown blind + rule by 4 followers: the measures of SPEC-FLOCK.md, printed and in JSON.
    let rule = format!("blind+rule:{policy}");
    let text = ok(
        &["eval", "--policy", &rule, "--config", plane, "--followers", "4", "--episodes", "2", "--summary", "s.json"],
        &dir,
    );
    assert!(text.contains("collisions") && text.contains("LoS") && text.contains("min separation"), "{text}");
    let s: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(dir.join("s.json")).unwrap()).unwrap();
    assert_eq!(s["flock"]["followers"], 4);
    assert!(s["flock"]["min_separation_worst"].as_f64().unwrap() >= 0.0);
    assert!(s["flock"]["collisions"].is_u64() && s["flock"]["los"].is_number());
    // A one-plane policy of another k is refused by name of both layouts; a flock of no
    // neighbour slots is refused at config load, naming the key.
    std::fs::write(dir.join("k2.toml"), "[flock]\nsame_altitude = true\nneighbours = 2\n").unwrap();
    ok(&["train", "--in-process", "--config", "k2.toml", "--followers", "2", "--episodes", "4", "--out", "k2"], &dir);
    let k2 = dir.join("k2/policy.safetensors");
    let out = flock(&["eval", "--policy", k2.to_str().unwrap(), "--config", plane, "--episodes", "1"], &dir);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success() && err.contains("2 neighbour slots") && err.contains("4 neighbour slots"), "{err}");
    std::fs::write(dir.join("k0.toml"), "[flock]\nsame_altitude = true\nneighbours = 0\n").unwrap();
    let out = flock(&["train", "--config", "k0.toml", "--episodes", "2", "--out", "k0"], &dir);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success() && err.contains("flock.neighbours"), "{err}");
    assert!(!dir.join("k0").exists(), "a refused run left its folder");
    // The separation term read at RK4 substeps is the in-process trainer's: over processes
    // it is refused before anything starts, in process it trains.
    std::fs::write(dir.join("worst.toml"), "[flock]\nsame_altitude = true\nseparation_term = \"worst_substep\"\n")
        .unwrap();
    let out = flock(&["train", "--config", "worst.toml", "--episodes", "2", "--out", "worst"], &dir);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success() && err.contains("flock.separation_term") && err.contains("--in-process"), "{err}");
    assert!(!dir.join("worst").exists(), "a refused run left its folder");
    ok(
        &["train", "--in-process", "--config", "worst.toml", "--followers", "2", "--episodes", "4", "--out", "worst"],
        &dir,
    );
}
