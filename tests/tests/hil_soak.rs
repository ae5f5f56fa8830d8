//! The soak's smoke (`hil soak`, docs/performance.md#soak for the 30-minute figures): a short
//! soak on the light fault-matrix scene, so that CI runs the sampler, the windows and their
//! verdicts; the long run on the crowded scene is a separate command.

#[test]
fn a_short_soak_samples_every_process_and_judges_each_window() {
    let out = std::env::temp_dir().join(format!("exc-soak-{}", std::process::id()));
    let tests::HilRun {
        report: v,
        output: text,
        success,
    } = tests::hil_report(
        &[
            "soak",
            "--can",
            "shm",
            "--scenario",
            "fault-base",
            "--minutes",
            "0.75",
            "--window-minutes",
            "0.25",
        ],
        &out,
    );
    for x in v["verdicts"].as_array().expect("verdicts") {
        assert_ne!(x["outcome"], "fail", "{x}");
    }
    assert!(success, "{text}");
    let soak = &v["soak"];
    // every process of the stack and the simulator, read from /proc, each many times
    let names: Vec<&str> = soak["memory"]
        .as_array()
        .expect("memory")
        .iter()
        .filter_map(|m| m["process"].as_str())
        .collect();
    for want in ["safety-core", "perception", "mapping", "recorder", "hil"] {
        assert!(names.contains(&want), "{want} not sampled: {names:?}");
    }
    for m in soak["memory"].as_array().expect("memory") {
        assert!(m["samples"].as_u64() >= Some(20), "{m}");
        assert!(m["first_kib"].as_u64() > Some(1024), "{m}");
    }
    // three whole windows of 15 s, each with its chains
    let windows = soak["latency"].as_array().expect("latency");
    assert_eq!(windows.len(), 3, "{windows:?}");
    for w in windows {
        assert!(w["chains"].as_u64() > Some(100), "{w}");
    }
    for name in [
        "soak: no process's memory grows",
        "soak: the latency tail does not grow",
    ] {
        assert!(
            v["verdicts"]
                .as_array()
                .expect("verdicts")
                .iter()
                .any(|x| x["name"] == name && x["outcome"] == "pass"),
            "{name}"
        );
    }
    let _ = std::fs::remove_dir_all(&out);
}
