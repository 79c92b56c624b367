//! Aligned plain-text tables for human output: the one renderer of every binary.

/// A table with a header row and, by default, a rule under it; the first column is
/// left-aligned, and each other column right-aligned when all its cells are numbers
/// (or, with [`Table::right_aligned`], always).
#[derive(Clone, Debug)]
pub struct Table {
    header: Vec<String>,
    rows: Vec<Vec<String>>,
    rule: bool,
    always_right: bool,
}

impl Table {
    pub fn new<S: Into<String>>(header: impl IntoIterator<Item = S>) -> Self {
        Table {
            header: header.into_iter().map(Into::into).collect(),
            rows: Vec::new(),
            rule: true,
            always_right: false,
        }
    }

    /// Without the rule of dashes under the header.
    pub fn without_rule(mut self) -> Self {
        self.rule = false;
        self
    }

    /// Every column but the first right-aligned, numbers or not.
    pub fn right_aligned(mut self) -> Self {
        self.always_right = true;
        self
    }

    /// A table of `rows` under `header`.
    pub fn with_rows(mut self, rows: impl IntoIterator<Item = Vec<String>>) -> Self {
        self.rows.extend(rows);
        self
    }

    pub fn row<S: Into<String>>(&mut self, cells: impl IntoIterator<Item = S>) {
        self.rows.push(cells.into_iter().map(Into::into).collect());
    }

    pub fn render(&self) -> String {
        let cols = self.header.len();
        let mut widths: Vec<usize> = self.header.iter().map(|h| h.chars().count()).collect();
        for row in &self.rows {
            for (w, cell) in widths.iter_mut().zip(row) {
                *w = (*w).max(cell.chars().count());
            }
        }
        let numeric: Vec<bool> = (0..cols)
            .map(|c| {
                c > 0
                    && (self.always_right
                        || self.rows.iter().all(|r| {
                            r.get(c).is_none_or(|cell| {
                                // Numbers, "12.3 ± 0.4", "0.0100 *", "52x", "-".
                                cell.split_whitespace().all(|p| {
                                    matches!(p, "±" | "-" | "*")
                                        || p.trim_end_matches('x').parse::<f64>().is_ok()
                                })
                            })
                        }))
            })
            .collect();
        let line = |cells: &[String]| -> String {
            let mut out = String::new();
            for (i, cell) in cells.iter().enumerate().take(cols) {
                let pad = widths[i] - cell.chars().count();
                if i > 0 {
                    out.push_str("  ");
                }
                if !numeric[i] {
                    out.push_str(cell);
                    out.push_str(&" ".repeat(pad));
                } else {
                    out.push_str(&" ".repeat(pad));
                    out.push_str(cell);
                }
            }
            out.trim_end().to_string()
        };
        let mut out = line(&self.header);
        out.push('\n');
        if self.rule {
            let total: usize = widths.iter().sum::<usize>() + 2 * cols.saturating_sub(1);
            out.push_str(&"-".repeat(total));
            out.push('\n');
        }
        for row in &self.rows {
            out.push_str(&line(row));
            out.push('\n');
        }
        out
    }
}

/// A Markdown (GitHub) table: the header, the `---` rule, one line per row.
pub fn markdown_table(header: &[String], rows: &[Vec<String>]) -> String {
    let mut s = format!(
        "| {} |\n|{}|\n",
        header.join(" | "),
        vec!["---"; header.len()].join("|")
    );
    for r in rows {
        s.push_str(&format!("| {} |\n", r.join(" | ")));
    }
    s
}

#[cfg(test)]
mod tests {
    use super::Table;

    #[test]
    fn aligns_columns() {
        let mut t = Table::new(["metric", "score"]);
        t.row(["BLEU", "29.79"]);
        t.row(["chrF2++", "5.00"]);
        assert_eq!(
            t.render(),
            "metric   score\n--------------\nBLEU     29.79\nchrF2++   5.00\n"
        );
    }

    #[test]
    fn right_aligned_without_rule() {
        let t = Table::new(["task", "split"])
            .right_aligned()
            .without_rule()
            .with_rows([vec!["open_drawer".to_string(), "train".to_string()]]);
        assert_eq!(t.render(), "task         split\nopen_drawer  train\n");
    }
}
