//! [`Rows`]: a list of rows of numbers, `[[1.0, 2.0], [3.0, 4.0]]` on the wire, held in
//! one buffer.
//!
//! A plan of horizon `N` is `N` input rows and `N + 1` state rows. Held as
//! `Vec<Vec<f64>>` it costs one heap block per row: about 40 for `N = 22`, some 800 for
//! the 17 answers of one sample, each allocated by the parser and freed by the
//! controller within its sample. `Rows` holds the numbers of every row in one buffer
//! and where each row ends in another: two blocks whatever the horizon. The JSON form is
//! unchanged, and rows of unequal lengths stay representable, so that a malformed plan
//! still parses and is rejected by the check that names its entry
//! ([`crate::HorizonResult::validate_plan`]).

use std::fmt;
use std::ops::{Index, IndexMut, Range};

use serde::de::{DeserializeSeed, SeqAccess, Visitor};
use serde::ser::SerializeSeq;
use serde::{Deserialize, Deserializer, Serialize, Serializer};

/// Rows of numbers in one buffer, `[[1.0, 2.0], [3.0, 4.0]]` on the wire.
///
/// ```
/// use mpc_protocol::Rows;
///
/// let rows: Rows = serde_json::from_str("[[1.0, 2.0], [3.0]]").unwrap();
/// assert_eq!(rows.len(), 2);
/// assert_eq!(&rows[0], &[1.0, 2.0]);
/// assert_eq!(rows.row(1), Some(&[3.0][..]));
/// assert_eq!(rows.width(), None, "the rows differ in length");
/// assert_eq!(serde_json::to_string(&rows).unwrap(), "[[1.0,2.0],[3.0]]");
/// ```
#[derive(Clone, Default, PartialEq)]
pub struct Rows {
    /// Every row's numbers, one row after the other.
    values: Vec<f64>,
    /// `ends[k]`: where row `k` ends in `values` (it starts where row `k - 1` ends).
    ends: Vec<usize>,
}

impl Rows {
    /// No rows.
    #[must_use]
    pub fn new() -> Self {
        Self::default()
    }

    /// No rows, with room for `rows` rows of `width` numbers.
    #[must_use]
    pub fn with_capacity(rows: usize, width: usize) -> Self {
        Self {
            values: Vec::with_capacity(rows.saturating_mul(width)),
            ends: Vec::with_capacity(rows),
        }
    }

    /// Rows of `width` numbers each, cut from `values` (row-major). A last row shorter
    /// than `width` is kept as it is; `width` 0 gives no rows.
    #[must_use]
    pub fn from_row_major(values: Vec<f64>, width: usize) -> Self {
        let ends = if width == 0 {
            Vec::new()
        } else {
            (1..=values.len().div_ceil(width))
                .map(|k| (k * width).min(values.len()))
                .collect()
        };
        Self { values, ends }
    }

    /// Appends a row.
    pub fn push(&mut self, row: &[f64]) {
        self.values.extend_from_slice(row);
        self.ends.push(self.values.len());
    }

    /// Number of rows.
    #[must_use]
    pub fn len(&self) -> usize {
        self.ends.len()
    }

    /// Whether there are no rows.
    #[must_use]
    pub fn is_empty(&self) -> bool {
        self.ends.is_empty()
    }

    fn span(&self, k: usize) -> Range<usize> {
        let start = if k == 0 { 0 } else { self.ends[k - 1] };
        start..self.ends[k]
    }

    /// Row `k`, if there is one.
    #[must_use]
    pub fn row(&self, k: usize) -> Option<&[f64]> {
        (k < self.len()).then(|| &self.values[self.span(k)])
    }

    /// The last row, if there is one.
    #[must_use]
    pub fn last(&self) -> Option<&[f64]> {
        self.len().checked_sub(1).and_then(|k| self.row(k))
    }

    /// The rows in order.
    #[must_use]
    pub fn iter(&self) -> Iter<'_> {
        Iter {
            rows: self,
            next: 0,
        }
    }

    /// Every number, row after row.
    #[must_use]
    pub fn row_major(&self) -> &[f64] {
        &self.values
    }

    /// Every number, row after row, taken out.
    #[must_use]
    pub fn into_row_major(self) -> Vec<f64> {
        self.values
    }

    /// The common length of the rows: `Some(w)` when every row has `w` numbers (`Some(0)`
    /// for no rows), `None` when they differ.
    #[must_use]
    pub fn width(&self) -> Option<usize> {
        let first = self.ends.first().copied().unwrap_or(0);
        self.ends
            .iter()
            .enumerate()
            .all(|(k, &end)| end == (k + 1) * first)
            .then_some(first)
    }

    /// The rows as one vector each.
    #[must_use]
    pub fn to_vecs(&self) -> Vec<Vec<f64>> {
        self.iter().map(<[f64]>::to_vec).collect()
    }
}

impl Index<usize> for Rows {
    type Output = [f64];

    /// Row `k`.
    ///
    /// # Panics
    ///
    /// If there is no row `k` (use [`Rows::row`] to ask).
    fn index(&self, k: usize) -> &[f64] {
        let span = self.span(k);
        &self.values[span]
    }
}

impl IndexMut<usize> for Rows {
    fn index_mut(&mut self, k: usize) -> &mut [f64] {
        let span = self.span(k);
        &mut self.values[span]
    }
}

impl fmt::Debug for Rows {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_list().entries(self.iter()).finish()
    }
}

impl<R: AsRef<[f64]>> FromIterator<R> for Rows {
    fn from_iter<I: IntoIterator<Item = R>>(iter: I) -> Self {
        let mut rows = Self::new();
        for row in iter {
            rows.push(row.as_ref());
        }
        rows
    }
}

impl From<Vec<Vec<f64>>> for Rows {
    fn from(rows: Vec<Vec<f64>>) -> Self {
        rows.iter().collect()
    }
}

impl From<&[Vec<f64>]> for Rows {
    fn from(rows: &[Vec<f64>]) -> Self {
        rows.iter().collect()
    }
}

impl<'a> IntoIterator for &'a Rows {
    type Item = &'a [f64];
    type IntoIter = Iter<'a>;

    fn into_iter(self) -> Iter<'a> {
        self.iter()
    }
}

/// The rows of a [`Rows`], in order ([`Rows::iter`]).
#[derive(Debug, Clone)]
pub struct Iter<'a> {
    rows: &'a Rows,
    next: usize,
}

impl<'a> Iterator for Iter<'a> {
    type Item = &'a [f64];

    fn next(&mut self) -> Option<&'a [f64]> {
        let row = self.rows.row(self.next)?;
        self.next += 1;
        Some(row)
    }

    fn size_hint(&self) -> (usize, Option<usize>) {
        let left = self.rows.len() - self.next;
        (left, Some(left))
    }
}

impl ExactSizeIterator for Iter<'_> {}

impl Serialize for Rows {
    fn serialize<S: Serializer>(&self, serializer: S) -> Result<S::Ok, S::Error> {
        let mut seq = serializer.serialize_seq(Some(self.len()))?;
        for row in self.iter() {
            seq.serialize_element(row)?;
        }
        seq.end()
    }
}

impl<'de> Deserialize<'de> for Rows {
    fn deserialize<D: Deserializer<'de>>(deserializer: D) -> Result<Self, D::Error> {
        deserializer.deserialize_seq(RowsVisitor)
    }
}

struct RowsVisitor;

impl<'de> Visitor<'de> for RowsVisitor {
    type Value = Rows;

    fn expecting(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str("an array of arrays of numbers")
    }

    fn visit_seq<A: SeqAccess<'de>>(self, mut seq: A) -> Result<Rows, A::Error> {
        let mut rows = Rows::with_capacity(seq.size_hint().unwrap_or(0), 0);
        while seq
            .next_element_seed(RowSeed {
                values: &mut rows.values,
            })?
            .is_some()
        {
            rows.ends.push(rows.values.len());
        }
        Ok(rows)
    }
}

/// Parses one row straight into the shared buffer.
struct RowSeed<'a> {
    values: &'a mut Vec<f64>,
}

impl<'de> DeserializeSeed<'de> for RowSeed<'_> {
    type Value = ();

    fn deserialize<D: Deserializer<'de>>(self, deserializer: D) -> Result<(), D::Error> {
        deserializer.deserialize_seq(self)
    }
}

impl<'de> Visitor<'de> for RowSeed<'_> {
    type Value = ();

    fn expecting(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str("an array of numbers")
    }

    fn visit_seq<A: SeqAccess<'de>>(self, mut seq: A) -> Result<(), A::Error> {
        while let Some(value) = seq.next_element::<f64>()? {
            self.values.push(value);
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn json_round_trip_keeps_rows_and_their_lengths() {
        for text in [
            "[]",
            "[[]]",
            "[[1.5]]",
            "[[1.0,2.0],[3.0,4.0]]",
            "[[1.0],[],[2.0,3.0]]",
        ] {
            let rows: Rows = serde_json::from_str(text).expect(text);
            let nested: Vec<Vec<f64>> = serde_json::from_str(text).expect(text);
            assert_eq!(rows.to_vecs(), nested, "{text}");
            assert_eq!(serde_json::to_string(&rows).expect("serializes"), text);
            assert_eq!(Rows::from(nested), rows);
        }
    }

    #[test]
    fn non_numbers_are_rejected_with_serde_position() {
        for text in ["[1.0]", "[[\"a\"]]", "{}", "[[1.0], 2.0]", "[[null]]"] {
            let err = serde_json::from_str::<Rows>(text).expect_err(text);
            assert!(err.is_data(), "{text}: {err}");
        }
    }

    #[test]
    fn width_is_common_row_length_or_none() {
        assert_eq!(Rows::new().width(), Some(0));
        assert_eq!(Rows::from_row_major(vec![1.0; 6], 3).width(), Some(3));
        assert_eq!(Rows::from_row_major(vec![1.0; 7], 3).width(), None);
        let ragged: Rows = [vec![1.0], vec![1.0, 2.0]].iter().collect();
        assert_eq!(ragged.width(), None);
    }

    #[test]
    fn index_row_and_iteration_agree() {
        let mut rows = Rows::from_row_major((0..6).map(f64::from).collect(), 2);
        assert_eq!(rows.len(), 3);
        assert_eq!(&rows[2], &[4.0, 5.0]);
        rows[1][0] = -1.0;
        assert_eq!(rows.row(1), Some(&[-1.0, 3.0][..]));
        assert_eq!(rows.row(3), None);
        assert_eq!(rows.last(), Some(&[4.0, 5.0][..]));
        let collected: Vec<&[f64]> = rows.iter().collect();
        assert_eq!(collected.len(), 3);
        assert_eq!(rows.row_major(), &[0.0, 1.0, -1.0, 3.0, 4.0, 5.0]);
    }
}
