//! `mapping progress` on table 6.1's numbers, and its refusals.

use std::process::Command;

fn run(args: &[&str], log: &std::path::Path) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_mapping"))
        .args(["progress", "--log"])
        .arg(log)
        .args(args)
        .output()
        .expect("run mapping progress")
}

#[test]
fn progress_cli_reproduces_table_6_2_and_names_bad_logs() {
    let dir = std::env::temp_dir().join(format!("exc-mapping-prog-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("dir");
    let log = dir.join("digs.csv");
    // table 6.1, digs 1, 2 and 15
    std::fs::write(
        &log,
        "dig,accumulated_ground_m3,accumulated_bucket_m3\n1,0.018,0.009\n2,0.034,0.016\n15,0.13,0.116\n",
    )
    .expect("write");
    let o = run(&["--planned", "0.14", "--offset", "0.010"], &log);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let j: serde_json::Value = serde_json::from_slice(&o.stdout).expect("JSON");
    let rows = j["rows"].as_array().expect("rows");
    let pct = |r: &serde_json::Value, k: &str| (r[k].as_f64().expect(k) * 100.0).round();
    // table 6.2: dig 1 13 / 6 / 14 %, dig 15 93 / 83 / 90 %
    assert_eq!(
        (
            pct(&rows[0], "ground_rate"),
            pct(&rows[0], "bucket_rate"),
            pct(&rows[0], "bucket_based_rate")
        ),
        (13.0, 6.0, 14.0),
        "{j}"
    );
    assert_eq!(
        (
            pct(&rows[2], "ground_rate"),
            pct(&rows[2], "bucket_rate"),
            pct(&rows[2], "bucket_based_rate")
        ),
        (93.0, 83.0, 90.0),
        "{j}"
    );
    assert!(
        j["fit_slope"].is_number() && j["fit_offset_m3"].is_number(),
        "{j}"
    );
    // a row that is not a number, and a header without the columns: named with file and line
    std::fs::write(&log, "ground_m3,bucket_m3\n0.01,0.005\n0.02,oops\n").expect("write");
    let o = run(&["--planned", "0.14"], &log);
    assert!(!o.status.success());
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(
        e.contains("digs.csv") && e.contains("line 3") && e.contains("oops"),
        "{e}"
    );
    std::fs::write(&log, "a,b\n1,2\n").expect("write");
    let o = run(&["--planned", "0.14"], &log);
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success() && e.contains("ground_m3"), "{e}");
    let _ = std::fs::remove_dir_all(&dir);
}
