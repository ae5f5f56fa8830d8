//! `perception decode --pcap F --out points.csv` on the shipped capture.
use std::process::Command;

#[test]
fn decode_writes_the_documented_csv() {
    let out = std::env::temp_dir().join(format!("exc-decode-{}.csv", std::process::id()));
    let pcap = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/data/VLP_16_Single.pcap");
    let o = Command::new(env!("CARGO_BIN_EXE_perception"))
        .args(["decode", "--pcap", pcap, "--out"])
        .arg(&out)
        .output()
        .expect("run perception decode");
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let summary = String::from_utf8_lossy(&o.stdout);
    assert!(
        summary.contains("827 data packets, 155 position packets skipped")
            && summary.contains("13 revolutions, 0 malformed"),
        "{summary}"
    );
    let text = std::fs::read_to_string(&out).expect("csv");
    let mut lines = text.lines();
    assert_eq!(
        lines.next(),
        Some("revolution,x,y,z,intensity,ring,azimuth_deg,time_offset_us")
    );
    let first: Vec<&str> = lines.next().expect("a point").split(',').collect();
    assert_eq!(first.len(), 8);
    assert!(text.lines().count() > 150_000);
    let _ = std::fs::remove_file(&out);
}

#[test]
fn detect_on_pcap_and_pcd_and_a_corrupt_pcd() {
    let dir = std::env::temp_dir().join(format!("exc-detect-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("dir");
    let pcap = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/data/VLP_16_Single.pcap");
    let bin = env!("CARGO_BIN_EXE_perception");
    let run = |args: &[&str]| Command::new(bin).args(args).output().expect("run");
    let pcd = dir.join("cloud.pcd");
    let o = run(&[
        "decode",
        "--pcap",
        pcap,
        "--out",
        pcd.to_str().expect("utf8"),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    for (flag, input) in [("--pcap", pcap), ("--pcd", pcd.to_str().expect("utf8"))] {
        let out = dir.join("boxes.csv");
        let o = run(&["detect", flag, input, "--out", out.to_str().expect("utf8")]);
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        let text = std::fs::read_to_string(&out).expect("csv");
        assert!(text.starts_with("revolution,id,x,y,z,l,w,h,points\n"));
        assert!(text.lines().count() > 1, "no box from {flag}");
    }
    let bad = dir.join("bad.pcd");
    std::fs::write(&bad, b"VERSION 0.7\nFIELDS x y z\nSIZE 4 4 four\n").expect("write");
    let o = run(&[
        "detect",
        "--pcd",
        bad.to_str().expect("utf8"),
        "--out",
        dir.join("x.csv").to_str().expect("utf8"),
    ]);
    assert!(!o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("bad.pcd is not a usable PCD file") && err.contains("header at byte 25"),
        "{err}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}
