//! A report table: a polars DataFrame (numbers stay numbers, written to CSV as they are)
//! plus how to show it (which columns, paired as `[V_N; V_E]` cells, how many decimals),
//! rendered to GitHub Markdown and LaTeX (plain `tabular` with `\hline`, no packages).

use polars::prelude::*;

use crate::error::ReportError;

/// One column as shown: a single DataFrame column, or two shown as `[a; b]`.
#[derive(Clone, Debug)]
pub struct DisplayColumn {
    pub header: String,
    pub columns: Vec<String>,
    pub decimals: usize,
}

impl DisplayColumn {
    /// One column shown as is.
    #[must_use]
    pub fn single(header: &str, column: &str, decimals: usize) -> Self {
        Self {
            header: header.to_string(),
            columns: vec![column.to_string()],
            decimals,
        }
    }

    /// Two columns shown as `[a; b]`.
    #[must_use]
    pub fn pair(header: &str, a: &str, b: &str, decimals: usize) -> Self {
        Self {
            header: header.to_string(),
            columns: vec![a.to_string(), b.to_string()],
            decimals,
        }
    }
}

/// A finished table.
#[derive(Clone, Debug)]
pub struct Table {
    /// File stem under `tables/` (`speed_table_ii`, ...).
    pub name: String,
    pub title: String,
    /// The assumptions and the meaning of the columns.
    pub caption: String,
    pub df: DataFrame,
    pub display: Vec<DisplayColumn>,
}

/// The values of one column while a table is built.
#[derive(Clone, Debug)]
pub enum ColumnData {
    Text(Vec<String>),
    Number(Vec<Option<f64>>),
}

/// Builds a DataFrame column by column, rows in insertion order.
#[derive(Default)]
pub struct TableBuilder {
    columns: Vec<(String, ColumnData)>,
}

impl TableBuilder {
    /// Adds a text column.
    pub fn text(&mut self, name: &str, values: Vec<String>) -> &mut Self {
        self.columns.push((name.to_string(), ColumnData::Text(values)));
        self
    }

    /// Adds a numeric column (`None` = empty cell).
    pub fn number(&mut self, name: &str, values: Vec<Option<f64>>) -> &mut Self {
        self.columns.push((name.to_string(), ColumnData::Number(values)));
        self
    }

    /// The DataFrame.
    pub fn build(&self, table: &str) -> Result<DataFrame, ReportError> {
        let height = self.columns.first().map_or(0, |(_, c)| match c {
            ColumnData::Text(v) => v.len(),
            ColumnData::Number(v) => v.len(),
        });
        let cols = self
            .columns
            .iter()
            .map(|(name, data)| match data {
                ColumnData::Text(v) => Column::new(name.as_str().into(), v.clone()),
                ColumnData::Number(v) => Column::new(name.as_str().into(), v.clone()),
            })
            .collect();
        DataFrame::new(height, cols).map_err(|e| ReportError::table(table, e))
    }
}

fn cell(df: &DataFrame, column: &str, row: usize, decimals: usize) -> String {
    let Ok(col) = df.column(column) else {
        return "?".into();
    };
    match col.get(row) {
        Ok(AnyValue::Null) | Err(_) => "-".into(),
        Ok(AnyValue::String(s)) => s.to_string(),
        Ok(AnyValue::StringOwned(s)) => s.to_string(),
        Ok(AnyValue::Float64(v)) => format_number(v, decimals),
        Ok(v) => v.to_string(),
    }
}

/// A number with `decimals` places; `-0.00` is shown as `0.00`.
#[must_use]
pub fn format_number(v: f64, decimals: usize) -> String {
    let s = format!("{v:.decimals$}");
    if s.starts_with('-') && s[1..].chars().all(|c| c == '0' || c == '.') {
        s[1..].to_string()
    } else {
        s
    }
}

impl Table {
    /// The shown cells, row by row.
    #[must_use]
    pub fn cells(&self) -> Vec<Vec<String>> {
        (0..self.df.height())
            .map(|row| {
                self.display
                    .iter()
                    .map(|d| {
                        let parts: Vec<String> = d
                            .columns
                            .iter()
                            .map(|c| cell(&self.df, c, row, d.decimals))
                            .collect();
                        if parts.len() == 1 {
                            parts[0].clone()
                        } else {
                            format!("[{}]", parts.join("; "))
                        }
                    })
                    .collect()
            })
            .collect()
    }

    /// GitHub Markdown: a heading, the table, the caption.
    #[must_use]
    pub fn to_markdown(&self) -> String {
        let esc = |s: &str| s.replace('|', "\\|");
        let mut out = format!("### {}\n\n", self.title);
        let headers: Vec<String> = self.display.iter().map(|d| esc(&d.header)).collect();
        out += &format!("| {} |\n", headers.join(" | "));
        out += &format!("|{}\n", "---|".repeat(headers.len()));
        for row in self.cells() {
            let row: Vec<String> = row.iter().map(|c| esc(c)).collect();
            out += &format!("| {} |\n", row.join(" | "));
        }
        out += &format!("\n{}\n", self.caption);
        out
    }

    /// A LaTeX `table` with a `tabular` (first column left, the others right aligned).
    #[must_use]
    pub fn to_latex(&self) -> String {
        let n = self.display.len();
        let align: String = (0..n).map(|i| if i == 0 { 'l' } else { 'r' }).collect();
        let mut out = String::from("\\begin{table}[ht]\n\\centering\n");
        out += &format!(
            "\\caption{{{}. {}}}\n",
            latex_escape(&self.title),
            latex_escape(&self.caption)
        );
        out += &format!("\\label{{tab:{}}}\n", self.name.replace('_', "-"));
        out += &format!("\\begin{{tabular}}{{{align}}}\n\\hline\n");
        let headers: Vec<String> = self.display.iter().map(|d| latex_escape(&d.header)).collect();
        out += &format!("{} \\\\\n\\hline\n", headers.join(" & "));
        for row in self.cells() {
            let row: Vec<String> = row.iter().map(|c| latex_escape(c)).collect();
            out += &format!("{} \\\\\n", row.join(" & "));
        }
        out += "\\hline\n\\end{tabular}\n\\end{table}\n";
        out
    }
}

/// Escapes LaTeX's special characters.
#[must_use]
pub fn latex_escape(s: &str) -> String {
    let mut out = String::with_capacity(s.len());
    for c in s.chars() {
        match c {
            '\\' => out += "\\textbackslash{}",
            '&' | '%' | '$' | '#' | '_' | '{' | '}' => {
                out.push('\\');
                out.push(c);
            }
            '~' => out += "\\textasciitilde{}",
            '^' => out += "\\textasciicircum{}",
            _ => out.push(c),
        }
    }
    out
}
