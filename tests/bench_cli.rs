//! `flock bench transport` runs between real processes and reports every figure with the
//! samples it was asked for.

mod support;

use std::process::Command;

#[test]
fn the_transport_benchmark_measures_every_channel() {
    let out = Command::new(support::flock())
        .args(["bench", "transport", "--followers", "2", "--transitions", "300", "--weights", "100", "--json"])
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let r: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    for (key, samples) in [
        ("transition_push_1_follower", 300),
        ("transition_send_call_1_follower", 300),
        ("transition_push_n_followers", 600),
        ("weights_to_every_follower", 100),
        ("weights_publish_call", 100),
    ] {
        let f = &r[key];
        assert_eq!(f["samples"], samples, "{key}: {r}");
        let (p50, p99) = (f["p50_us"].as_f64().unwrap(), f["p99_us"].as_f64().unwrap());
        assert!(p50 > 0.0 && p50 <= p99 && p99 <= f["max_us"].as_f64().unwrap(), "{key}: {f}");
    }
    assert_eq!(r["actor_parameters"], 100_609);
}

/// The same figures with the learner on another host: two network namespaces and a veth
/// link made by the benchmark, a gateway on each (needs root; without it the test says so).
#[test]
fn the_transport_benchmark_measures_across_a_veth_link() {
    let out = Command::new(support::flock())
        .args(["bench", "transport", "--followers", "2", "--transitions", "200", "--weights", "100"])
        .args(["--burst", "2000", "--across", "veth", "--json"])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    if err.contains("cannot create network namespaces") {
        eprintln!("SKIPPED: {err}");
        return;
    }
    assert!(out.status.success(), "{err}");
    let r: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let x = &r["across_veth"];
    for (key, samples) in
        [("transition_push_1_follower", 200), ("transition_push_n_followers", 400), ("weights_to_every_follower", 100)]
    {
        assert_eq!(x[key]["samples"], samples, "{key}: {x}");
        // A network hop (two gateways, TCP) costs more than shared memory at the median.
        assert!(x[key]["p50_us"].as_f64().unwrap() > r[key]["p50_us"].as_f64().unwrap(), "{key}: {r}");
    }
    for t in [&r["throughput_transitions_per_s"], &x["throughput_transitions_per_s"]] {
        assert!(t.as_f64().unwrap() > 1000.0, "{r}");
    }
}
