//! Which cells lie within the inflation radius of a source cell, as bits: the dilation of the
//! sources by the disc, row by row. The safety zone (paper Fig. 7) needs no distance, only
//! whether one is within the radius, and a bit per cell a word of 64 at a time costs a small
//! fraction of an exact distance transform over the same cells (an 8 m room at 1 cm: some
//! 170 M instructions each time the matrix was read again from the map).

/// Slack on the squared radius so that a cell exactly at the radius counts as inside.
pub const RADIUS_SLACK: f64 = 1e-9;

/// The cells within the squared radius `radius2_cells` (cells², [`RADIUS_SLACK`] included) of
/// a cell, row by row: `(dr, half)` for the cells `(−half..=half, dr)`, each row at most once.
/// It reaches every cell whose squared distance passes the test: floor(radius) alone leaves
/// out, where the radius is a hair below a whole number of cells (0.17 m / 0.01 m = 16.999…),
/// the cells at that number.
pub fn disc_rows(radius2_cells: f64) -> Vec<(i32, i32)> {
    let reach = (radius2_cells + RADIUS_SLACK).sqrt().floor() as i32;
    (-reach..=reach)
        .filter_map(|dr| {
            (0..=reach)
                .rev()
                .find(|dc| f64::from(dc * dc + dr * dr) <= radius2_cells + RADIUS_SLACK)
                .map(|half| (dr, half))
        })
        .collect()
}

/// The cells within the disc of a source, row-major in rows of `words_per_row(width)` words
/// (bit `c % 64` of word `r · words_per_row + c / 64` for cell (`c`, `r`)); bits past `width`
/// are 0. `disc_rows` holds the disc as `(dr, half)` rows (cells `−half..=half` in row `dr`,
/// each row at most once), `is_source` takes a row-major cell index.
pub fn disc_dilation(
    width: usize,
    height: usize,
    disc_rows: &[(i32, i32)],
    is_source: impl Fn(usize) -> bool,
) -> Vec<u64> {
    let wpr = words_per_row(width);
    let mut out = vec![0u64; wpr * height];
    let reach = disc_rows
        .iter()
        .map(|&(_, half)| half)
        .max()
        .unwrap_or(0)
        .max(0) as usize;
    // The row's sources dilated along the row by 0, 1, … reach cells.
    let mut along = vec![0u64; wpr * (reach + 1)];
    for r in 0..height {
        let row = &mut along[..wpr];
        row.fill(0);
        let mut any = false;
        for c in 0..width {
            if is_source(r * width + c) {
                row[c >> 6] |= 1 << (c & 63);
                any = true;
            }
        }
        if !any {
            continue;
        }
        for k in 1..=reach {
            let (done, next) = along.split_at_mut(k * wpr);
            let prev = &done[(k - 1) * wpr..];
            let next = &mut next[..wpr];
            for j in 0..wpr {
                let left = (prev[j] << 1) | if j > 0 { prev[j - 1] >> 63 } else { 0 };
                let right = (prev[j] >> 1) | if j + 1 < wpr { prev[j + 1] << 63 } else { 0 };
                next[j] = prev[j] | left | right;
            }
        }
        for &(dr, half) in disc_rows {
            let Some(target) = r.checked_add_signed(dr as isize).filter(|&t| t < height) else {
                continue;
            };
            let from = &along[half as usize * wpr..(half as usize + 1) * wpr];
            for (o, v) in out[target * wpr..(target + 1) * wpr].iter_mut().zip(from) {
                *o |= v;
            }
        }
    }
    // The dilation runs past the row's end into its last word: not cells.
    if !width.is_multiple_of(64) {
        let keep = (1u64 << (width % 64)) - 1;
        for r in 0..height {
            out[r * wpr + wpr - 1] &= keep;
        }
    }
    out
}

/// Words per row of [`disc_dilation`]'s bits.
pub fn words_per_row(width: usize) -> usize {
    width.div_ceil(64)
}

/// Whether cell (`c`, `r`) is set in [`disc_dilation`]'s bits for a grid `width` wide.
#[inline]
pub fn is_set(bits: &[u64], width: usize, c: usize, r: usize) -> bool {
    bits[r * words_per_row(width) + (c >> 6)] >> (c & 63) & 1 != 0
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::edt::squared_edt;
    use proptest::prelude::*;

    proptest! {
        /// A cell is set exactly where the distance transform puts a source within the
        /// radius: across word boundaries, at the grid's edges, with no source at all.
        #[test]
        fn dilation_is_the_distance_transform_within_the_radius(
            w in 1usize..150,
            h in 1usize..40,
            seed in any::<u64>(),
            density in 0.0..0.05f64,
            radius in prop_oneof![
                0.0..9.0f64,
                // A hair below a whole number of cells, as 0.15 m / 0.05 m and 0.7 m / 0.1 m.
                Just(0.15 / 0.05),
                Just(0.7 / 0.1),
                Just(4.0),
            ],
        ) {
            let mut s = seed | 1;
            let sources: Vec<bool> = (0..w * h)
                .map(|_| {
                    s ^= s << 13;
                    s ^= s >> 7;
                    s ^= s << 17;
                    (s % 10_000) as f64 / 10_000.0 < density
                })
                .collect();
            let r2 = radius * radius;
            let bits = disc_dilation(w, h, &disc_rows(r2), |i| sources[i]);
            let d2 = squared_edt(w, h, |i| sources[i]);
            for r in 0..h {
                for c in 0..w {
                    prop_assert_eq!(is_set(&bits, w, c, r), d2[r * w + c] <= r2 + RADIUS_SLACK, "({}, {})", c, r);
                }
                let last = bits[r * words_per_row(w) + words_per_row(w) - 1];
                if !w.is_multiple_of(64) {
                    prop_assert_eq!(last >> (w % 64), 0, "bits past the row's end");
                }
            }
        }
    }
}
