//! One stored experience tuple (z, a_r, g, z') of Algorithms 2 and 3.

/// A state transition as the learner saves it, borrowed: what `push` takes and `get`
/// returns. Buffers store rows of [`Transition::row_len`] f32, (z, action, reward, z'),
/// so a buffer of any observation width is one flat allocation.
///
/// `z` and `z_next` are the observations as the learner receives them (normalisation is
/// the learner's business, so a change of normaliser never invalidates a buffer), both
/// of the buffer's width; `action` is in actor units [-1, 1]; `reward` is the immediate
/// reward g.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Transition<'a> {
    pub z: &'a [f32],
    pub action: f32,
    pub reward: f32,
    pub z_next: &'a [f32],
}

impl<'a> Transition<'a> {
    /// f32 per stored row for observations of `width` values: z, action, reward, z'
    /// (14 for SPEC.md's 6, the checkpoint row of format version 1).
    pub const fn row_len(width: usize) -> usize {
        2 * width + 2
    }

    /// The transition stored in `row` (exactly [`Transition::row_len`]`(width)` values).
    ///
    /// # Panics
    /// If `row` is not that long.
    #[inline]
    pub fn from_row(row: &'a [f32], width: usize) -> Self {
        assert_eq!(row.len(), Self::row_len(width), "a row of width {width} holds {} values", Self::row_len(width));
        let (z, rest) = row.split_at(width);
        Transition { z, action: rest[0], reward: rest[1], z_next: &rest[2..] }
    }

    /// Writes the row of [`Transition::from_row`] into `row`.
    ///
    /// # Panics
    /// As [`Transition::check_width`], or if `row` is not `row_len(width)` long.
    #[inline]
    pub fn write_row(&self, width: usize, row: &mut [f32]) {
        self.check_width(width);
        let (z, rest) = row.split_at_mut(width);
        z.copy_from_slice(self.z);
        rest[0] = self.action;
        rest[1] = self.reward;
        rest[2..].copy_from_slice(self.z_next);
    }

    /// # Panics
    /// If `z` or `z_next` is not `width` long: storing a transition of another width is
    /// a programming error (callers check widths where transitions come in).
    #[inline]
    pub fn check_width(&self, width: usize) {
        assert!(
            self.z.len() == width && self.z_next.len() == width,
            "a transition with z of {} and z' of {} values, the buffer stores width {width}",
            self.z.len(),
            self.z_next.len()
        );
    }

    /// Values in z (and in z').
    pub fn width(&self) -> usize {
        self.z.len()
    }
}
