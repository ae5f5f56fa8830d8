//! `safety-core track`: the same recorded inputs give byte-identical output files, a malformed
//! file is refused with its line and column, and a row the core refuses ends the run loudly
//! (or, with `--keep-going`, is reported and counted).
use std::fmt::Write as _;
use std::process::Command;

fn write_inputs(dir: &std::path::Path) -> (std::path::PathBuf, std::path::PathBuf) {
    let mut d = String::from("t_s,x_m,y_m,z_m,l_m,w_m,h_m\n");
    let mut m =
        String::from("t_s,boom_stroke_m,arm_stroke_m,bucket_stroke_m,swing_rad,swing_rate_rad_s\n");
    for k in 0..80 {
        let t = k as f64 * 0.1;
        let _ = writeln!(d, "{t:.1},{:.3},{:.3},0.9,0.5,0.5,1.8", 0.5, 4.0 - 0.4 * t);
        let _ = writeln!(d, "{t:.1},5.0,-5.0,0.9,2.0,4.0,2.0");
        for j in 0..10 {
            let tm = t + j as f64 * 0.01;
            let _ = writeln!(m, "{tm:.2},0.15,0.1,0.12,{:.4},0.3", 0.3 * tm);
        }
    }
    let (dp, mp) = (dir.join("detections.csv"), dir.join("machine.csv"));
    std::fs::write(&dp, d).expect("write");
    std::fs::write(&mp, m).expect("write");
    (dp, mp)
}

fn run_with(
    d: &std::path::Path,
    m: &std::path::Path,
    out: &std::path::Path,
    extra: &[&str],
) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_safety-core"))
        .args(["track", "--detections"])
        .arg(d)
        .arg("--machine")
        .arg(m)
        .arg("--out")
        .arg(out)
        .args(extra)
        .output()
        .expect("run safety-core track")
}

fn run(d: &std::path::Path, m: &std::path::Path, out: &std::path::Path) -> std::process::Output {
    run_with(d, m, out, &[])
}

#[test]
fn same_inputs_give_byte_identical_output() {
    let dir = std::env::temp_dir().join(format!("exc-track-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("dir");
    let (d, m) = write_inputs(&dir);
    let (a, b) = (dir.join("a.csv"), dir.join("b.csv"));
    assert!(run(&d, &m, &a).status.success());
    assert!(run(&d, &m, &b).status.success());
    let (ta, tb) = (std::fs::read(&a).expect("a"), std::fs::read(&b).expect("b"));
    assert_eq!(ta, tb, "two runs differ");
    let text = String::from_utf8(ta).expect("utf8");
    assert!(text.starts_with("t_s,id,state,rated,x_m,y_m,z_m,vx_m_s,vy_m_s,vz_m_s,px_m,py_m,pz_m,ttc_s,warning_index,level\n"));
    assert!(
        text.lines().any(|l| l.contains(",confirmed,yes,")),
        "{text}"
    );
    // malformed input: refused, nothing written, the reason on stderr
    std::fs::write(
        &d,
        "t_s,x_m,y_m,z_m,l_m,w_m,h_m\n0.0,1.0,oops,0.9,0.5,0.5,1.8\n",
    )
    .expect("write");
    let bad = dir.join("bad.csv");
    let o = run(&d, &m, &bad);
    assert!(!o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains(&format!("{} line 2: column 3 (y_m) = `oops`", d.display())),
        "{err}"
    );
    assert!(!bad.exists());
    let _ = std::fs::remove_dir_all(&dir);
}

/// A stroke outside the linkage on every row: before, the run wrote only the header and exited
/// 0 ("no tracks", no reason). Now it fails naming the file, the line and the reason; with
/// `--keep-going` it writes every track (not rated), reports each refused row and their count.
#[test]
fn refused_rows_fail_loudly_or_are_counted() {
    let dir = std::env::temp_dir().join(format!("exc-track-refused-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("dir");
    let (d, m) = write_inputs(&dir);
    let text = std::fs::read_to_string(&m).expect("read");
    std::fs::write(&m, text.replace(",0.15,0.1,0.12,", ",0.25,0.25,0.25,")).expect("write");
    let out = dir.join("out.csv");
    let o = run(&d, &m, &out);
    assert!(!o.status.success(), "a refused row must fail the run");
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains(&format!(
            "{} line 2: refused: machine state refused:",
            m.display()
        )),
        "{err}"
    );
    assert!(err.contains("--keep-going"), "{err}");
    assert!(!out.exists());
    let o = run_with(&d, &m, &out, &["--keep-going"]);
    assert!(o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("800 rows refused and skipped (--keep-going)"),
        "{err}"
    );
    assert_eq!(
        err.lines().filter(|l| l.contains(": refused: ")).count(),
        800
    );
    let csv = std::fs::read_to_string(&out).expect("output");
    assert!(csv.lines().count() > 100, "{csv}");
    assert!(csv
        .lines()
        .skip(1)
        .all(|l| l.split(',').nth(3) == Some("no")));
    let _ = std::fs::remove_dir_all(&dir);
}
