//! Header-addressed CSV as the stack's logs and labelled maps are written: a header row,
//! comma-separated fields without quoting, blank lines skipped, fields trimmed. One reader for
//! mapping's dig log, machine log and labelled 5D rows, the offline safety tracker's inputs and
//! the HIL's read-back of the 5D map; each keeps its own error enum and takes a [`FieldError`]
//! into it (`From`), so a bad field is always reported with its 1-based line and column name.
//!
//! Hand-written rather than the `csv` crate: these files never quote or escape, the readers
//! need the header's column positions and the line of each row, and the whole reader is the
//! few lines below.

/// A field that is not what its column needs.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct FieldError {
    /// 1-based line of the file.
    pub line: usize,
    /// What is wrong, naming the column and the field.
    pub what: String,
}

/// A CSV text split into its header and rows (borrowing the text).
#[derive(Debug, Clone)]
pub struct Table<'a> {
    /// The header row as written.
    pub header: &'a str,
    cols: Vec<&'a str>,
    rows: Vec<(usize, &'a str)>,
}

impl<'a> Table<'a> {
    /// The table of `text`; `None` when it has no header row (empty or blank).
    pub fn parse(text: &'a str) -> Option<Self> {
        let mut lines = text
            .lines()
            .enumerate()
            .filter(|(_, l)| !l.trim().is_empty());
        let (_, header) = lines.next()?;
        Some(Self {
            header,
            cols: header.split(',').map(str::trim).collect(),
            rows: lines.map(|(i, l)| (i + 1, l)).collect(),
        })
    }

    /// The position of the column `name`.
    pub fn column(&self, name: &str) -> Option<usize> {
        self.cols.iter().position(|c| *c == name)
    }

    /// The name of column `col` ("?" past the header).
    pub fn name(&self, col: usize) -> &'a str {
        self.cols.get(col).copied().unwrap_or("?")
    }

    /// The rows, in file order.
    pub fn rows(&self) -> impl Iterator<Item = Row<'a>> + '_ {
        self.rows.iter().map(|&(line, l)| Row {
            line,
            fields: l.split(',').map(str::trim).collect(),
        })
    }
}

/// One data row.
#[derive(Debug, Clone)]
pub struct Row<'a> {
    /// 1-based line of the file.
    pub line: usize,
    fields: Vec<&'a str>,
}

impl<'a> Row<'a> {
    /// The number of fields in the row.
    pub fn len(&self) -> usize {
        self.fields.len()
    }

    /// Whether the row has no fields (never, for a row of [`Table::rows`]: a blank line is
    /// skipped, and any other has at least one).
    pub fn is_empty(&self) -> bool {
        self.fields.is_empty()
    }

    /// The fields, in column order.
    pub fn fields(&self) -> &[&'a str] {
        &self.fields
    }

    /// The field in column `col` (empty when the row is shorter).
    pub fn field(&self, col: usize) -> &'a str {
        self.fields.get(col).copied().unwrap_or("")
    }

    /// An error about this row.
    pub fn error(&self, what: impl Into<String>) -> FieldError {
        FieldError {
            line: self.line,
            what: what.into(),
        }
    }

    /// The finite number in column `col` (`name` for the message).
    pub fn number(&self, col: usize, name: &str) -> Result<f64, FieldError> {
        let Some(v) = self.fields.get(col) else {
            return Err(self.error(format!("no {name} column ({} fields)", self.fields.len())));
        };
        v.parse::<f64>()
            .ok()
            .filter(|x| x.is_finite())
            .ok_or_else(|| self.error(format!("{name} `{v}` is not a finite number")))
    }

    /// Like [`Self::number`], but an empty or missing field is `None` (not measured).
    pub fn optional_number(&self, col: usize, name: &str) -> Result<Option<f64>, FieldError> {
        match self.field(col) {
            "" => Ok(None),
            _ => self.number(col, name).map(Some),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn columns_by_name_rows_with_their_lines() {
        let t = Table::parse("\n a , b \n1, 2\n\n3,x\n4\n").expect("header");
        assert_eq!(t.header, " a , b ");
        assert_eq!(
            (t.column("a"), t.column("b"), t.column("c")),
            (Some(0), Some(1), None)
        );
        assert_eq!((t.name(1), t.name(2)), ("b", "?"));
        let rows: Vec<Row<'_>> = t.rows().collect();
        assert_eq!(rows.iter().map(|r| r.line).collect::<Vec<_>>(), [3, 5, 6]);
        assert_eq!(rows[0].number(1, "b"), Ok(2.0));
        let e = rows[1].number(1, "b").unwrap_err();
        assert_eq!(
            (e.line, e.what.as_str()),
            (5, "b `x` is not a finite number")
        );
        assert_eq!(
            rows[2].number(1, "b").unwrap_err().what,
            "no b column (1 fields)"
        );
        assert_eq!(rows[2].optional_number(1, "b"), Ok(None));
        assert!(rows[0].number(0, "a").is_ok() && Table::parse(" \n\n").is_none());
        assert!(Table::parse("a\ninf\n")
            .expect("t")
            .rows()
            .all(|r| r.number(0, "a").is_err()));
    }
}
