//! Where the LP's rows go: [`Sink`] counts them per family on the first pass and writes
//! them into an [`Assembly`] afterwards.

use crate::solvers::scp::sparse::Assembly;

/// Where a row's entries go: counted on the first pass (with the rows and entries of each
/// family of constraints), written afterwards.
pub(crate) struct Sink<'a> {
    asm: Option<&'a mut Assembly>,
    /// The next row.
    pub(crate) row: usize,
    /// Rows and entries per family (counting pass only), and the current family.
    families: Vec<RowFamily>,
    cur: usize,
}

impl<'a> Sink<'a> {
    /// A sink that counts rows and entries (the first pass).
    pub(crate) fn counting() -> Self {
        Sink { asm: None, row: 0, families: Vec::new(), cur: 0 }
    }

    /// A sink that writes into `asm` (after [`Assembly::begin`]).
    pub(crate) fn filling(asm: &'a mut Assembly) -> Self {
        Sink { asm: Some(asm), row: 0, families: Vec::new(), cur: 0 }
    }

    /// The families counted so far.
    pub(crate) fn into_families(self) -> Vec<RowFamily> {
        self.families
    }

    /// Adds `v` at column `col` of the current row.
    #[inline]
    pub(crate) fn e(&mut self, col: usize, v: f64) {
        if let Some(a) = self.asm.as_deref_mut() {
            a.a(self.row, col, v);
        } else if let Some(f) = self.families.get_mut(self.cur) {
            f.entries += 1;
        }
    }

    /// Ends the current row with right-hand side `b`.
    #[inline]
    pub(crate) fn end(&mut self, b: f64) {
        if let Some(a) = self.asm.as_deref_mut() {
            a.b[self.row] = b;
        } else if let Some(f) = self.families.get_mut(self.cur) {
            f.rows += 1;
        }
        self.row += 1;
    }

    /// The rows that follow belong to family `name` (counting pass only).
    pub(crate) fn family(&mut self, name: &'static str) {
        if self.asm.is_none() {
            self.cur = match self.families.iter().position(|f| f.name == name) {
                Some(k) => k,
                None => {
                    self.families.push(RowFamily { name, rows: 0, entries: 0 });
                    self.families.len() - 1
                }
            };
        }
    }
}

/// Rows and structural entries of one family of the LP's constraints (as written in
/// `formulations/CONVEX.md`), from the counting pass of the first solve.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct RowFamily {
    /// What the rows say.
    pub name: &'static str,
    /// Number of rows.
    pub rows: usize,
    /// Structural entries (before duplicates are merged).
    pub entries: usize,
}
