//! Exact squared Euclidean distance transform (Felzenszwalb & Huttenlocher 2012, "Distance
//! transforms of sampled functions"), used to grow the safety zone of paper §4 (Fig. 7) with a
//! true Euclidean radius instead of a square kernel.
//!
//! Distances are between cell centres, in cells; squared distances between integer lattice
//! points are integers and are computed exactly in `f64`.

/// Squared distance from each cell to the nearest source cell, in cells², row-major
/// (`index = row · width + col`). Cells with no source at all get `f64::INFINITY`.
pub fn squared_edt(width: usize, height: usize, is_source: impl Fn(usize) -> bool) -> Vec<f64> {
    let mut d = vec![f64::INFINITY; width * height];
    for (i, v) in d.iter_mut().enumerate() {
        if is_source(i) {
            *v = 0.0;
        }
    }
    let n = width.max(height);
    let mut scratch = Scratch::new(n);
    // Columns first, then rows.
    let mut column = vec![0.0; height];
    for c in 0..width {
        for r in 0..height {
            column[r] = d[r * width + c];
        }
        scratch.transform(&mut column);
        for r in 0..height {
            d[r * width + c] = column[r];
        }
    }
    for row in d.chunks_exact_mut(width.max(1)) {
        scratch.transform(row);
    }
    d
}

/// Buffers for the 1-D lower envelope of parabolas.
struct Scratch {
    /// Sites (positions) of the parabolas in the envelope.
    v: Vec<usize>,
    /// Boundaries between envelope pieces.
    z: Vec<f64>,
    /// Copy of the input.
    f: Vec<f64>,
}

impl Scratch {
    fn new(n: usize) -> Self {
        Self {
            v: vec![0; n],
            z: vec![0.0; n + 1],
            f: vec![0.0; n],
        }
    }

    /// In place: `f[q] ← min_p (q − p)² + f[p]`. Only finite samples become parabolas, so an
    /// infinite input never pollutes the envelope.
    fn transform(&mut self, f: &mut [f64]) {
        let n = f.len();
        self.f[..n].copy_from_slice(f);
        let src = &self.f[..n];
        let mut k: isize = -1;
        for q in 0..n {
            let fq = src[q];
            if !fq.is_finite() {
                continue;
            }
            let qf = q as f64;
            loop {
                if k < 0 {
                    k = 0;
                    self.v[0] = q;
                    self.z[0] = f64::NEG_INFINITY;
                    self.z[1] = f64::INFINITY;
                    break;
                }
                let p = self.v[k as usize];
                let pf = p as f64;
                let s = ((fq + qf * qf) - (src[p] + pf * pf)) / (2.0 * qf - 2.0 * pf);
                if s <= self.z[k as usize] {
                    k -= 1;
                } else {
                    k += 1;
                    self.v[k as usize] = q;
                    self.z[k as usize] = s;
                    self.z[k as usize + 1] = f64::INFINITY;
                    break;
                }
            }
        }
        if k < 0 {
            return; // no source on this line: stays infinite
        }
        let mut j = 0usize;
        for (q, out) in f.iter_mut().enumerate() {
            let qf = q as f64;
            while self.z[j + 1] < qf {
                j += 1;
            }
            let p = self.v[j];
            let dp = qf - p as f64;
            *out = dp * dp + src[p];
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn brute(width: usize, height: usize, src: &[bool]) -> Vec<f64> {
        (0..width * height)
            .map(|i| {
                let (c, r) = ((i % width) as i64, (i / width) as i64);
                src.iter()
                    .enumerate()
                    .filter(|(_, s)| **s)
                    .map(|(j, _)| {
                        let (sc, sr) = ((j % width) as i64, (j / width) as i64);
                        ((c - sc).pow(2) + (r - sr).pow(2)) as f64
                    })
                    .fold(f64::INFINITY, f64::min)
            })
            .collect()
    }

    #[test]
    fn single_source_gives_squared_distances() {
        let d = squared_edt(5, 4, |i| i == 2 * 5 + 1);
        assert_eq!(d[2 * 5 + 1], 0.0);
        assert_eq!(d[2 * 5 + 4], 9.0);
        assert_eq!(d[4], 13.0); // (c 4, r 0): 3² + 2²
        assert_eq!(d[0], 1.0 + 4.0);
    }

    #[test]
    fn no_source_stays_infinite() {
        assert!(squared_edt(3, 3, |_| false).iter().all(|v| v.is_infinite()));
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(200))]
        #[test]
        fn matches_brute_force(w in 1usize..24, h in 1usize..24, bits in proptest::collection::vec(proptest::bool::weighted(0.08), 576)) {
            let src: Vec<bool> = bits[..w * h].to_vec();
            let got = squared_edt(w, h, |i| src[i]);
            prop_assert_eq!(got, brute(w, h, &src));
        }
    }
}
