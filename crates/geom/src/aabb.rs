//! Axis-aligned boxes of points: the crop index's blocks (`scene.rs`) and the bounded k-d
//! tree's nodes (`box_tree.rs`).

use nalgebra::Point3;

/// An axis-aligned box; empty (`lo > hi`, at infinite distance) when it holds no point.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Aabb {
    pub lo: [f32; 3],
    pub hi: [f32; 3],
}

impl Aabb {
    pub const EMPTY: Self = Self {
        lo: [f32::INFINITY; 3],
        hi: [f32::NEG_INFINITY; 3],
    };

    /// Grows the box to hold `p`. A NaN coordinate leaves its axis as it was; the point's other
    /// coordinates may widen the box, which only costs a scan (no crop takes a NaN point).
    pub fn add(&mut self, p: &Point3<f32>) {
        for a in 0..3 {
            // One compare-and-select each (a NaN compares false).
            if p[a] < self.lo[a] {
                self.lo[a] = p[a];
            }
            if p[a] > self.hi[a] {
                self.hi[a] = p[a];
            }
        }
    }

    pub fn join(&mut self, other: &Self) {
        for a in 0..3 {
            self.lo[a] = self.lo[a].min(other.lo[a]);
            self.hi[a] = self.hi[a].max(other.hi[a]);
        }
    }

    /// Squared distance from `q` to the box (0 inside, infinite for an empty box). Summed in
    /// the order of a point's `x² + y² + z²`, so it is never more than the squared distance to
    /// any point the box holds, rounding included (float subtraction and sums are monotone).
    #[inline]
    pub fn dist2(&self, q: &[f32; 3]) -> f32 {
        let mut d = 0.0;
        for ((&q, &lo), &hi) in q.iter().zip(&self.lo).zip(&self.hi) {
            let e = (lo - q).max(q - hi).max(0.0);
            d += e * e;
        }
        d
    }

    /// Squared distance between two boxes (0 when they touch or overlap): never more than the
    /// squared distance between any point of one and any point of the other, rounding
    /// included, as for [`Self::dist2`].
    #[inline]
    pub fn dist2_to(&self, other: &Self) -> f32 {
        let mut d = 0.0;
        for a in 0..3 {
            let e = (other.lo[a] - self.hi[a])
                .max(self.lo[a] - other.hi[a])
                .max(0.0);
            d += e * e;
        }
        d
    }
}
