//! Polygons of a scenario's walls and objects: a convex one is one convex shape; a concave one
//! (an L-shaped wall, a U of shelves) is cut into triangles by ear clipping, so that the
//! laser and the robot meet its real outline instead of its hull.

/// Twice the signed area of a polygon (positive when its vertices run counter-clockwise).
fn doubled_area(points: &[[f64; 2]]) -> f64 {
    let n = points.len();
    (0..n)
        .map(|i| {
            let (a, b) = (points[i], points[(i + 1) % n]);
            a[0] * b[1] - b[0] * a[1]
        })
        .sum()
}

fn cross(o: [f64; 2], a: [f64; 2], b: [f64; 2]) -> f64 {
    (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])
}

/// Whether the polygon is convex (every turn the same way; straight runs allowed).
pub fn is_convex(points: &[[f64; 2]]) -> bool {
    let n = points.len();
    let sign = doubled_area(points).signum();
    (0..n).all(|i| cross(points[i], points[(i + 1) % n], points[(i + 2) % n]) * sign >= -1e-12)
}

/// Whether segments `a`–`b` and `c`–`d` cross or touch (collinear overlaps included).
fn segments_meet(a: [f64; 2], b: [f64; 2], c: [f64; 2], d: [f64; 2]) -> bool {
    let (d1, d2) = (cross(c, d, a), cross(c, d, b));
    let (d3, d4) = (cross(a, b, c), cross(a, b, d));
    if d1 * d2 < 0.0 && d3 * d4 < 0.0 {
        return true;
    }
    let on = |p: [f64; 2], q: [f64; 2], r: [f64; 2]| {
        cross(p, q, r).abs() < 1e-12
            && r[0] >= p[0].min(q[0])
            && r[0] <= p[0].max(q[0])
            && r[1] >= p[1].min(q[1])
            && r[1] <= p[1].max(q[1])
    };
    on(c, d, a) || on(c, d, b) || on(a, b, c) || on(a, b, d)
}

/// Why a polygon cannot be a wall: fewer than 3 vertices, no area, or edges that cross.
pub fn check_simple(points: &[[f64; 2]]) -> Result<(), String> {
    let n = points.len();
    if n < 3 {
        return Err(format!("needs at least 3 vertices, got {n}"));
    }
    if doubled_area(points).abs() < 1e-12 {
        return Err("has no area (its vertices are collinear)".into());
    }
    for i in 0..n {
        for j in i + 1..n {
            // Neighbouring edges share a vertex; every other pair must stay apart.
            if j == i + 1 || (i == 0 && j == n - 1) {
                continue;
            }
            let (a, b) = (points[i], points[(i + 1) % n]);
            let (c, d) = (points[j], points[(j + 1) % n]);
            if segments_meet(a, b, c, d) {
                return Err(format!(
                    "edges {i}–{} and {j}–{} cross: the outline must not touch itself",
                    (i + 1) % n,
                    (j + 1) % n
                ));
            }
        }
    }
    Ok(())
}

/// Cuts a simple polygon (checked by [`check_simple`]) into triangles by ear clipping; each
/// triangle is three indices into `points`, counter-clockwise.
pub fn triangulate(points: &[[f64; 2]]) -> Result<Vec<[usize; 3]>, String> {
    check_simple(points)?;
    let mut ring: Vec<usize> = (0..points.len()).collect();
    if doubled_area(points) < 0.0 {
        ring.reverse();
    }
    let mut triangles = Vec::with_capacity(points.len() - 2);
    while ring.len() > 3 {
        let n = ring.len();
        let ear = (0..n).find(|&k| {
            let (i, j, l) = (ring[(k + n - 1) % n], ring[k], ring[(k + 1) % n]);
            let (a, b, c) = (points[i], points[j], points[l]);
            if cross(a, b, c) <= 1e-12 {
                return false; // a reflex or straight corner is no ear
            }
            // No other vertex inside (or on) the triangle.
            ring.iter().all(|&m| {
                m == i
                    || m == j
                    || m == l
                    || !(cross(a, b, points[m]) >= 0.0
                        && cross(b, c, points[m]) >= 0.0
                        && cross(c, a, points[m]) >= 0.0)
            })
        });
        let Some(k) = ear else {
            return Err("could not be cut into triangles".into());
        };
        triangles.push([ring[(k + n - 1) % n], ring[k], ring[(k + 1) % n]]);
        ring.remove(k);
    }
    triangles.push([ring[0], ring[1], ring[2]]);
    Ok(triangles)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn area(points: &[[f64; 2]], tris: &[[usize; 3]]) -> f64 {
        tris.iter()
            .map(|t| 0.5 * cross(points[t[0]], points[t[1]], points[t[2]]))
            .sum()
    }

    #[test]
    fn an_l_shape_is_cut_into_triangles_of_its_own_area() {
        // An L: 2 × 2 less its upper-right 1 × 1, clockwise to check the reversal too.
        let l = [
            [0.0, 0.0],
            [0.0, 2.0],
            [1.0, 2.0],
            [1.0, 1.0],
            [2.0, 1.0],
            [2.0, 0.0],
        ];
        assert!(!is_convex(&l));
        let tris = triangulate(&l).unwrap();
        assert_eq!(tris.len(), 4);
        assert!((area(&l, &tris) - 3.0).abs() < 1e-12);
        assert!(tris.iter().all(|t| cross(l[t[0]], l[t[1]], l[t[2]]) > 0.0));
    }

    #[test]
    fn convex_and_bad_polygons_are_told_apart() {
        assert!(is_convex(&[[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]]));
        let bowtie = [[0.0, 0.0], [3.0, 1.0], [3.0, 0.0], [0.0, 2.0]];
        assert!(check_simple(&bowtie).unwrap_err().contains("cross"));
        let line = [[0.0, 0.0], [1.0, 0.0], [2.0, 0.0]];
        assert!(check_simple(&line).unwrap_err().contains("collinear"));
        assert!(check_simple(&[[0.0, 0.0], [1.0, 0.0]]).is_err());
    }
}
