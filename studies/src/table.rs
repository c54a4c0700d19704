//! Markdown tables as the study tools write them: a header, its alignment row, then one row a
//! line, each cell's `|` escaped so that a group's label cannot split its row.

use std::fmt::Write as _;

/// How a column's cells sit.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Align {
    /// Text: `---`.
    Left,
    /// Numbers: `---:`.
    Right,
}

/// A markdown table being written.
#[derive(Clone, Debug)]
pub struct Table {
    text: String,
    columns: usize,
}

impl Table {
    /// A table of `columns` (title and alignment), its alignment row spaced: `| --- | ---: |`.
    pub fn new(columns: &[(&str, Align)]) -> Self {
        let mut text = String::new();
        push_row(&mut text, columns.iter().map(|(title, _)| *title));
        text.push('|');
        for (_, align) in columns {
            text.push_str(match align {
                Align::Left => " --- |",
                Align::Right => " ---: |",
            });
        }
        text.push('\n');
        Self { text, columns: columns.len() }
    }

    /// A table of left-aligned `columns` with its alignment row tight: `|---|---|`.
    pub fn tight(columns: &[&str]) -> Self {
        let mut text = String::new();
        push_row(&mut text, columns.iter().copied());
        text.push('|');
        text.push_str(&"---|".repeat(columns.len()));
        text.push('\n');
        Self { text, columns: columns.len() }
    }

    /// Adds a row: as many cells as the table has columns.
    ///
    /// # Panics
    /// With another number of cells: a table whose rows do not match its header is a bug of the
    /// caller's, not of its input.
    pub fn row<S: AsRef<str>>(&mut self, cells: impl IntoIterator<Item = S>) -> &mut Self {
        let cells: Vec<S> = cells.into_iter().collect();
        assert_eq!(cells.len(), self.columns, "invariant: a row has a cell for each column");
        push_row(&mut self.text, cells.iter().map(AsRef::as_ref));
        self
    }

    /// The table's text, each line (the last too) ended by a newline.
    pub fn finish(self) -> String {
        self.text
    }
}

fn push_row<'a>(text: &mut String, cells: impl Iterator<Item = &'a str>) {
    text.push('|');
    for cell in cells {
        let _ = write!(text, " {} |", cell.replace('|', "\\|"));
    }
    text.push('\n');
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_table_aligns_its_columns_and_escapes_its_cells() {
        let mut table = Table::new(&[("group", Align::Left), ("runs", Align::Right)]);
        table.row(["a|b", "5"]).row(["c".to_owned(), "10".to_owned()]);
        assert_eq!(table.finish(), "| group | runs |\n| --- | ---: |\n| a\\|b | 5 |\n| c | 10 |\n");
        let mut tight = Table::tight(&["measure", "p"]);
        tight.row(["time", "0.046"]);
        assert_eq!(tight.finish(), "| measure | p |\n|---|---|\n| time | 0.046 |\n");
    }

    #[test]
    #[should_panic(expected = "a cell for each column")]
    fn a_row_of_the_wrong_width_is_refused() {
        Table::new(&[("group", Align::Left)]).row(["a", "b"]);
    }
}
