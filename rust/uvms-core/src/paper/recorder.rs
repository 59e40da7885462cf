//! A time series recorded row by row, each value written with its column's name: the names
//! are taken on the first row and checked on the others, so names and values cannot drift
//! apart.

use super::Trace;

#[derive(Debug, Default)]
pub(crate) struct Recorder {
    trace: Trace,
    col: usize,
    rows: usize,
}

impl Recorder {
    pub(crate) fn new() -> Self {
        Self::default()
    }

    /// `x` into the next column, named `name()` (called on the first row only).
    fn put_with(&mut self, name: impl FnOnce() -> String, x: f64) {
        if self.rows == 0 {
            self.trace.names.push(name());
            self.trace.columns.push(Vec::new());
        }
        self.trace.columns[self.col].push(x);
        self.col += 1;
    }

    pub(crate) fn put(&mut self, name: &str, x: f64) {
        if self.rows > 0 {
            debug_assert_eq!(self.trace.names[self.col], name, "column order changed");
        }
        self.put_with(|| name.to_string(), x);
    }

    /// `values` as columns `{prefix}{start}`, `{prefix}{start + 1}`, … `{suffix}`.
    pub(crate) fn put_indexed<'a>(
        &mut self,
        prefix: &str,
        start: usize,
        suffix: &str,
        values: impl IntoIterator<Item = &'a f64>,
    ) {
        for (i, x) in values.into_iter().enumerate() {
            self.put_with(|| format!("{prefix}{}{suffix}", start + i), *x);
        }
    }

    /// Close the row: every row has every column.
    pub(crate) fn end_row(&mut self) {
        assert_eq!(
            self.col,
            self.trace.names.len(),
            "a row with missing columns"
        );
        self.col = 0;
        self.rows += 1;
    }

    pub(crate) fn finish(self) -> Trace {
        self.trace
    }
}
