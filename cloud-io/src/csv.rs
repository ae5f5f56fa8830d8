//! Point clouds written as CSV with a header row `x,y,z,intensity`.

use crate::FilePoint;
use std::io::Write;

/// Writes CSV with a header row: `x,y,z,intensity`.
pub fn write_csv(out: &mut impl Write, pts: &[FilePoint]) -> std::io::Result<()> {
    writeln!(out, "x,y,z,intensity")?;
    for p in pts {
        writeln!(out, "{},{},{},{}", p[0], p[1], p[2], p[3])?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn header_then_one_row_per_point() {
        let mut csv = Vec::new();
        write_csv(&mut csv, &[[1.0, 2.0, 3.0, 4.0], [-1.5, 0.0, 2.25, 100.0]]).expect("csv");
        assert_eq!(
            String::from_utf8_lossy(&csv),
            "x,y,z,intensity\n1,2,3,4\n-1.5,0,2.25,100\n"
        );
    }
}
