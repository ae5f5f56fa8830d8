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
