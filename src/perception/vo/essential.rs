//! The essential matrix between two views of matched points: Nistér's five-point solver inside
//! RANSAC, run as OpenCV's `findEssentialMat` (method `RANSAC`) runs it — the same random
//! samples, the same stopping rule and the same inlier test — so that the tracker's decisions
//! stay what they were. OpenCV finds the solver's polynomial roots iteratively and spent about
//! 0.1 ms a sample on it; on a clip where a hand moves in front of the camera, RANSAC runs its
//! 1000 samples nearly every frame, and that was most of `vti track`'s time. Here the roots are a
//! companion matrix's eigenvalues.
//!
//! D. Nistér, "An efficient solution to the five-point relative pose problem", PAMI 2004.

use nalgebra::{Matrix3, SMatrix, Vector3};

/// What [`find`] found.
#[derive(Debug, Clone)]
pub struct Found {
    /// The essential matrix, of unit Frobenius norm: `x2ᵀ E x1 = 0` for a pair's positions in
    /// normalised coordinates.
    pub e: Matrix3<f64>,
    /// Which pairs agree with it.
    pub inlier: Vec<bool>,
}

/// The pinhole intrinsics that turn pixels into normalised coordinates, in pixels.
#[derive(Debug, Clone, Copy)]
pub struct Intrinsics {
    /// Focal length along x.
    pub fx: f64,
    /// Focal length along y.
    pub fy: f64,
    /// Principal point, x.
    pub cx: f64,
    /// Principal point, y.
    pub cy: f64,
}

/// The essential matrix of pixel pairs `(p1[i], p2[i])` by RANSAC: samples of five are drawn
/// until, with probability `confidence`, one of them was all inliers (at most `max_iters`); a
/// pair agrees with a model when its Sampson distance is within `threshold` pixels. The model
/// with the most agreeing pairs is kept, unrefined. `None` with fewer than five pairs or when no
/// sample gives a model.
pub fn find(
    p1: &[[f64; 2]],
    p2: &[[f64; 2]],
    k: Intrinsics,
    confidence: f64,
    threshold: f64,
    max_iters: usize,
) -> Option<Found> {
    let n = p1.len().min(p2.len());
    if n < 5 {
        return None;
    }
    let normalise = |p: &[f64; 2]| [(p[0] - k.cx) / k.fx, (p[1] - k.cy) / k.fy];
    let a: Vec<[f64; 2]> = p1[..n].iter().map(normalise).collect();
    let b: Vec<[f64; 2]> = p2[..n].iter().map(normalise).collect();
    // The threshold in normalised units, squared and compared in single precision, as OpenCV does.
    let t = threshold / ((k.fx + k.fy) / 2.0);
    let t = (t * t) as f32;
    let mut rng = Rng(u64::MAX);
    let mut best: Option<Found> = None;
    let mut best_count = 0;
    let mut mask = vec![false; n];
    let mut niters = max_iters.max(1);
    let mut iter = 0;
    while iter < niters {
        iter += 1;
        let sample = if n > 5 {
            rng.sample(n)
        } else {
            [0, 1, 2, 3, 4]
        };
        let models = five_point(&sample.map(|i| a[i]), &sample.map(|i| b[i]));
        for e in models {
            let count = agreeing(&e, &a, &b, t, &mut mask);
            if count > best_count.max(4) {
                best_count = count;
                best = Some(Found {
                    e,
                    inlier: mask.clone(),
                });
                niters = iterations(confidence, (n - count) as f64 / n as f64, niters);
            }
        }
    }
    best
}

/// OpenCV's `cv::RNG` seeded as its RANSAC seeds it: a multiply-with-carry generator.
struct Rng(u64);

impl Rng {
    fn next(&mut self) -> u32 {
        self.0 = (self.0 as u32 as u64) * 4_164_903_690 + (self.0 >> 32);
        self.0 as u32
    }

    /// Five distinct indices below `n`, drawn in order.
    fn sample(&mut self, n: usize) -> [usize; 5] {
        let mut s = [0usize; 5];
        for i in 0..5 {
            s[i] = loop {
                let k = (self.next() % n as u32) as usize;
                if !s[..i].contains(&k) {
                    break k;
                }
            };
        }
        s
    }
}

/// How many samples are enough for `confidence` that one was all inliers, with a share
/// `outliers` of outliers (at most `most`).
fn iterations(confidence: f64, outliers: f64, most: usize) -> usize {
    let p = confidence.clamp(0.0, 1.0);
    let ep = outliers.clamp(0.0, 1.0);
    let num = (1.0 - p).max(f64::MIN_POSITIVE);
    let denom = 1.0 - (1.0 - ep).powi(5);
    if denom < f64::MIN_POSITIVE {
        return 0;
    }
    let (num, denom) = (num.ln(), denom.ln());
    if denom >= 0.0 || -num >= most as f64 * -denom {
        most
    } else {
        // Round half to even, as `cvRound` does.
        (num / denom).round_ties_even() as usize
    }
}

/// Marks in `mask` the pairs whose Sampson distance to `e` is within `t` (squared, normalised
/// units) and counts them.
fn agreeing(e: &Matrix3<f64>, a: &[[f64; 2]], b: &[[f64; 2]], t: f32, mask: &mut [bool]) -> usize {
    let mut count = 0;
    for ((p, q), m) in a.iter().zip(b).zip(mask.iter_mut()) {
        let x1 = Vector3::new(p[0], p[1], 1.0);
        let x2 = Vector3::new(q[0], q[1], 1.0);
        let ex1 = e * x1;
        let etx2 = e.tr_mul(&x2);
        let c = x2.dot(&ex1);
        let d = ex1.x * ex1.x + ex1.y * ex1.y + etx2.x * etx2.x + etx2.y * etx2.y;
        *m = ((c * c / d) as f32) <= t;
        count += *m as usize;
    }
    count
}

/// Exponents (of x, y, z) of the monomials up to degree two, and up to three: the cubic ones
/// in the order the elimination needs (the ten it eliminates first, x²z and x², y²z and y², xyz
/// and xy paired, then x, y and 1 times powers of z).
const QUADRATIC: [[u8; 3]; 10] = [
    [2, 0, 0],
    [0, 2, 0],
    [0, 0, 2],
    [1, 1, 0],
    [1, 0, 1],
    [0, 1, 1],
    [1, 0, 0],
    [0, 1, 0],
    [0, 0, 1],
    [0, 0, 0],
];
const CUBIC: [[u8; 3]; 20] = [
    [3, 0, 0],
    [0, 3, 0],
    [2, 1, 0],
    [1, 2, 0],
    [2, 0, 1],
    [2, 0, 0],
    [0, 2, 1],
    [0, 2, 0],
    [1, 1, 1],
    [1, 1, 0],
    [1, 0, 2],
    [1, 0, 1],
    [1, 0, 0],
    [0, 1, 2],
    [0, 1, 1],
    [0, 1, 0],
    [0, 0, 3],
    [0, 0, 2],
    [0, 0, 1],
    [0, 0, 0],
];
/// x, y, z and 1.
const LINEAR: [[u8; 3]; 4] = [[1, 0, 0], [0, 1, 0], [0, 0, 1], [0, 0, 0]];

const fn position<const N: usize>(list: &[[u8; 3]; N], e: [u8; 3]) -> usize {
    let mut i = 0;
    while i < N {
        if list[i][0] == e[0] && list[i][1] == e[1] && list[i][2] == e[2] {
            return i;
        }
        i += 1;
    }
    panic!("no such monomial");
}

/// Where the product of monomial i of `left` and linear monomial j is among `among`.
const fn products<const N: usize, const M: usize>(
    left: &[[u8; 3]; N],
    among: &[[u8; 3]; M],
) -> [[usize; 4]; N] {
    let mut t = [[0; 4]; N];
    let mut i = 0;
    while i < N {
        let mut j = 0;
        while j < 4 {
            let (a, b) = (left[i], LINEAR[j]);
            t[i][j] = position(among, [a[0] + b[0], a[1] + b[1], a[2] + b[2]]);
            j += 1;
        }
        i += 1;
    }
    t
}
const LL: [[usize; 4]; 4] = products(&LINEAR, &QUADRATIC);
const QL: [[usize; 4]; 10] = products(&QUADRATIC, &CUBIC);

type Linear = [f64; 4];
type Quadratic = [f64; 10];
type Cubic = [f64; 20];

fn mul_ll(a: &Linear, b: &Linear) -> Quadratic {
    let mut q = [0.0; 10];
    for i in 0..4 {
        for j in 0..4 {
            q[LL[i][j]] += a[i] * b[j];
        }
    }
    q
}

fn mul_ql(a: &Quadratic, b: &Linear) -> Cubic {
    let mut c = [0.0; 20];
    for i in 0..10 {
        for j in 0..4 {
            c[QL[i][j]] += a[i] * b[j];
        }
    }
    c
}

fn add<const N: usize>(a: &mut [f64; N], b: &[f64; N], s: f64) {
    for (x, y) in a.iter_mut().zip(b) {
        *x += s * y;
    }
}

/// The essential matrices (unit norm, up to ten) that carry the five normalised points `a` to
/// `b`.
fn five_point(a: &[[f64; 2]; 5], b: &[[f64; 2]; 5]) -> Vec<Matrix3<f64>> {
    // Each pair gives one linear equation in E's nine entries (row-major): x2ᵀ E x1 = 0.
    let mut q = SMatrix::<f64, 5, 9>::zeros();
    for i in 0..5 {
        let ([x1, y1], [x2, y2]) = (a[i], b[i]);
        let row = [x2 * x1, x2 * y1, x2, y2 * x1, y2 * y1, y2, x1, y1, 1.0];
        for (j, v) in row.into_iter().enumerate() {
            q[(i, j)] = v;
        }
    }
    let Some(basis) = null_space(q) else {
        return Vec::new();
    };
    // E = x X + y Y + z Z + W, each entry a linear polynomial in x, y, z.
    let e: [[Linear; 3]; 3] = std::array::from_fn(|r| {
        std::array::from_fn(|c| std::array::from_fn(|k| basis[k][3 * r + c]))
    });
    // Ten cubic constraints: det E = 0 and 2 E Eᵀ E − tr(E Eᵀ) E = 0.
    let mut rows = [[0.0; 20]; 10];
    let minor = |r1: usize, c1: usize, r2: usize, c2: usize| {
        let mut m = mul_ll(&e[r1][c1], &e[r2][c2]);
        add(&mut m, &mul_ll(&e[r1][c2], &e[r2][c1]), -1.0);
        m
    };
    add(&mut rows[0], &mul_ql(&minor(1, 1, 2, 2), &e[0][0]), 1.0);
    add(&mut rows[0], &mul_ql(&minor(1, 0, 2, 2), &e[0][1]), -1.0);
    add(&mut rows[0], &mul_ql(&minor(1, 0, 2, 1), &e[0][2]), 1.0);
    let eet: [[Quadratic; 3]; 3] = std::array::from_fn(|i| {
        std::array::from_fn(|j| {
            let mut s = [0.0; 10];
            for k in 0..3 {
                add(&mut s, &mul_ll(&e[i][k], &e[j][k]), 1.0);
            }
            s
        })
    });
    let mut trace = [0.0; 10];
    for i in 0..3 {
        add(&mut trace, &eet[i][i], 1.0);
    }
    for i in 0..3 {
        for j in 0..3 {
            let row = &mut rows[1 + 3 * i + j];
            for k in 0..3 {
                add(row, &mul_ql(&eet[i][k], &e[k][j]), 2.0);
            }
            add(row, &mul_ql(&trace, &e[i][j]), -1.0);
        }
    }
    let Some(reduced) = eliminate(rows) else {
        return Vec::new();
    };
    // With the first ten monomials eliminated, rows (4, 5), (6, 7) and (8, 9) lead with x²z and
    // x², y²z and y², xyz and xy: the first of each pair minus z times the second is free of
    // them, leaving x·[cubic in z] + y·[cubic in z] + [quartic in z] (coefficients of z⁰ up).
    let polys: [[Vec<f64>; 3]; 3] = std::array::from_fn(|k| {
        let (f, g) = (&reduced[4 + 2 * k], &reduced[5 + 2 * k]);
        // Columns 10..19: xz², xz, x, yz², yz, y, z³, z², z, 1.
        let x = vec![f[12], f[11] - g[12], f[10] - g[11], -g[10]];
        let y = vec![f[15], f[14] - g[15], f[13] - g[14], -g[13]];
        let one = vec![f[19], f[18] - g[19], f[17] - g[18], f[16] - g[17], -g[16]];
        [x, y, one]
    });
    let p = &polys;
    let cofactor = |r1: usize, c1: usize, r2: usize, c2: usize| {
        sub(
            &poly_mul(&p[r1][c1], &p[r2][c2]),
            &poly_mul(&p[r1][c2], &p[r2][c1]),
        )
    };
    let det = [
        poly_mul(&p[0][0], &cofactor(1, 1, 2, 2)),
        poly_mul(&p[0][1], &cofactor(1, 0, 2, 2)),
        poly_mul(&p[0][2], &cofactor(1, 0, 2, 1)),
    ];
    let det = sub(&add_poly(&det[0], &det[2]), &det[1]);
    let mut found = Vec::new();
    for z in real_roots(&det) {
        let at = |c: &Vec<f64>| c.iter().rev().fold(0.0, |acc, v| acc * z + v);
        let m = Matrix3::from_fn(|r, c| at(&p[r][c]));
        let Some(v) = null_vector(&m) else { continue };
        if v.z.abs() < 1e-10 {
            continue;
        }
        let (x, y) = (v.x / v.z, v.y / v.z);
        let mut ev = [0.0; 9];
        for (i, slot) in ev.iter_mut().enumerate() {
            *slot = x * basis[0][i] + y * basis[1][i] + z * basis[2][i] + basis[3][i];
        }
        let e = Matrix3::from_row_slice(&ev);
        let norm = e.norm();
        if norm > 0.0 && norm.is_finite() {
            found.push(e / norm);
        }
    }
    found
}

/// Four vectors spanning the null space of the 5×9 matrix `q` (the last is the one scaled by 1
/// in E = x X + y Y + z Z + W), by Gauss–Jordan elimination with full pivoting; `None` when its
/// rank is under five.
fn null_space(mut q: SMatrix<f64, 5, 9>) -> Option<[[f64; 9]; 4]> {
    let mut pivot_cols = [0usize; 5];
    let scale = q.amax();
    if scale == 0.0 || !scale.is_finite() {
        return None;
    }
    let mut used = [false; 9];
    for r in 0..5 {
        let (mut best, mut pr, mut pc) = (0.0, r, 0);
        for i in r..5 {
            for j in 0..9 {
                if !used[j] && q[(i, j)].abs() > best {
                    (best, pr, pc) = (q[(i, j)].abs(), i, j);
                }
            }
        }
        if best <= 1e-12 * scale {
            return None;
        }
        q.swap_rows(r, pr);
        used[pc] = true;
        pivot_cols[r] = pc;
        let p = q[(r, pc)];
        for j in 0..9 {
            q[(r, j)] /= p;
        }
        for i in 0..5 {
            if i != r {
                let f = q[(i, pc)];
                if f != 0.0 {
                    for j in 0..9 {
                        q[(i, j)] -= f * q[(r, j)];
                    }
                }
            }
        }
    }
    let mut basis = [[0.0; 9]; 4];
    let free = (0..9).filter(|j| !used[*j]);
    for (k, f) in free.enumerate() {
        basis[k][f] = 1.0;
        for r in 0..5 {
            basis[k][pivot_cols[r]] = -q[(r, f)];
        }
    }
    Some(basis)
}

/// The ten equations with their first ten columns reduced to the identity (partial pivoting);
/// `None` when those columns are singular.
fn eliminate(mut rows: [[f64; 20]; 10]) -> Option<[[f64; 20]; 10]> {
    for c in 0..10 {
        let pr = (c..10).max_by(|&i, &j| rows[i][c].abs().total_cmp(&rows[j][c].abs()))?;
        let p = rows[pr][c];
        if p.abs() < 1e-300 || !p.is_finite() {
            return None;
        }
        rows.swap(c, pr);
        let pivot = rows[c].map(|v| v / p);
        rows[c] = pivot;
        for (i, row) in rows.iter_mut().enumerate() {
            if i != c && row[c] != 0.0 {
                let f = row[c];
                for (x, y) in row.iter_mut().zip(&pivot) {
                    *x -= f * y;
                }
            }
        }
    }
    Some(rows)
}

fn poly_mul(a: &[f64], b: &[f64]) -> Vec<f64> {
    let mut out = vec![0.0; a.len() + b.len() - 1];
    for (i, x) in a.iter().enumerate() {
        for (j, y) in b.iter().enumerate() {
            out[i + j] += x * y;
        }
    }
    out
}

fn add_poly(a: &[f64], b: &[f64]) -> Vec<f64> {
    let mut out = vec![0.0; a.len().max(b.len())];
    for (i, x) in a.iter().enumerate() {
        out[i] += x;
    }
    for (i, y) in b.iter().enumerate() {
        out[i] += y;
    }
    out
}

fn sub(a: &[f64], b: &[f64]) -> Vec<f64> {
    add_poly(a, &b.iter().map(|v| -v).collect::<Vec<_>>())
}

/// The real roots of the polynomial with coefficients `c` (constant first): the eigenvalues of
/// its companion matrix that are real, each refined by two Newton steps.
fn real_roots(c: &[f64]) -> Vec<f64> {
    let Some(top) = c.iter().rposition(|v| *v != 0.0) else {
        return Vec::new();
    };
    let c = &c[..=top];
    let degree = c.len() - 1;
    if degree == 0 {
        return Vec::new();
    }
    let lead = c[degree];
    let mut m = nalgebra::DMatrix::<f64>::zeros(degree, degree);
    for j in 0..degree {
        m[(0, j)] = -c[degree - 1 - j] / lead;
    }
    for i in 1..degree {
        m[(i, i - 1)] = 1.0;
    }
    if m.iter().any(|v| !v.is_finite()) {
        return Vec::new();
    }
    let value = |z: f64| c.iter().rev().fold(0.0, |acc, v| acc * z + v);
    let slope = |z: f64| {
        c.iter()
            .enumerate()
            .skip(1)
            .rev()
            .fold(0.0, |acc, (i, v)| acc * z + i as f64 * v)
    };
    m.complex_eigenvalues()
        .iter()
        .filter(|r| r.im.abs() <= 1e-10 * r.re.abs().max(1.0))
        .map(|r| {
            let mut z = r.re;
            for _ in 0..2 {
                let d = slope(z);
                if d != 0.0 {
                    let next = z - value(z) / d;
                    if next.is_finite() {
                        z = next;
                    }
                }
            }
            z
        })
        .collect()
}

/// A unit vector `v` with `m v ≈ 0` (m of rank two): the cross product of the pair of rows
/// spanning the most.
fn null_vector(m: &Matrix3<f64>) -> Option<Vector3<f64>> {
    let rows = [
        m.row(0).transpose(),
        m.row(1).transpose(),
        m.row(2).transpose(),
    ];
    let v = [
        rows[0].cross(&rows[1]),
        rows[0].cross(&rows[2]),
        rows[1].cross(&rows[2]),
    ]
    .into_iter()
    .max_by(|a, b| a.norm().total_cmp(&b.norm()))?;
    let n = v.norm();
    (n > 0.0 && n.is_finite()).then(|| v / n)
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Rotation3;

    /// Points in front of two cameras, the second turned by `r` and moved by `t` (OpenCV: x2 =
    /// R x1 + t), as normalised image positions.
    fn scene(
        r: &Rotation3<f64>,
        t: &Vector3<f64>,
        n: usize,
        seed: u64,
    ) -> Vec<([f64; 2], [f64; 2])> {
        let mut s = seed;
        let mut unit = move || {
            s = s
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (s >> 11) as f64 / (1u64 << 53) as f64
        };
        (0..n)
            .map(|_| {
                let x = Vector3::new(4.0 * unit() - 2.0, 3.0 * unit() - 1.5, 2.0 + 6.0 * unit());
                let y = r * x + t;
                ([x.x / x.z, x.y / x.z], [y.x / y.z, y.y / y.z])
            })
            .collect()
    }

    /// Each pair's Sampson distance to `e`, pixels (about: normalised units times the focal
    /// length).
    fn sampson_px(e: &Matrix3<f64>, p1: &[[f64; 2]], p2: &[[f64; 2]], k: Intrinsics) -> Vec<f64> {
        let n = |p: &[f64; 2]| Vector3::new((p[0] - k.cx) / k.fx, (p[1] - k.cy) / k.fy, 1.0);
        p1.iter()
            .zip(p2)
            .map(|(a, b)| {
                let (x1, x2) = (n(a), n(b));
                let (ex1, etx2) = (e * x1, e.tr_mul(&x2));
                let d = ex1.x.powi(2) + ex1.y.powi(2) + etx2.x.powi(2) + etx2.y.powi(2);
                x2.dot(&ex1).abs() / d.sqrt() * (k.fx + k.fy) / 2.0
            })
            .collect()
    }

    fn essential_of(r: &Rotation3<f64>, t: &Vector3<f64>) -> Matrix3<f64> {
        let tx = t.cross_matrix();
        let e = tx * r.matrix();
        e / e.norm()
    }

    #[test]
    fn five_points_give_the_true_essential_matrix_among_their_solutions() {
        for seed in 0..20u64 {
            let r =
                Rotation3::from_euler_angles(0.02 * seed as f64, -0.3 + 0.03 * seed as f64, 0.05);
            let t = Vector3::new(0.3 - 0.05 * seed as f64, 0.1, 1.0).normalize();
            let pts = scene(&r, &t, 5, seed);
            let a: [[f64; 2]; 5] = std::array::from_fn(|i| pts[i].0);
            let b: [[f64; 2]; 5] = std::array::from_fn(|i| pts[i].1);
            let truth = essential_of(&r, &t);
            let sols = five_point(&a, &b);
            assert!(
                !sols.is_empty() && sols.len() <= 10,
                "seed {seed}: {} solutions",
                sols.len()
            );
            let nearest = sols
                .iter()
                .map(|e| (e - truth).norm().min((e + truth).norm()))
                .fold(f64::INFINITY, f64::min);
            assert!(
                nearest < 1e-8,
                "seed {seed}: nearest solution {nearest:e} away"
            );
            // Every solution satisfies the five epipolar constraints and E's own.
            for e in &sols {
                for i in 0..5 {
                    let x1 = Vector3::new(a[i][0], a[i][1], 1.0);
                    let x2 = Vector3::new(b[i][0], b[i][1], 1.0);
                    assert!(x2.dot(&(e * x1)).abs() < 1e-9);
                }
                assert!(
                    e.determinant().abs() < 1e-7,
                    "seed {seed}: det {:e}",
                    e.determinant()
                );
            }
        }
    }

    #[test]
    fn ransac_finds_the_motion_among_outliers_and_marks_them() {
        let r = Rotation3::from_euler_angles(0.01, 0.2, -0.02);
        let t = Vector3::new(-0.4, 0.05, 1.0).normalize();
        let k = Intrinsics {
            fx: 500.0,
            fy: 500.0,
            cx: 320.0,
            cy: 240.0,
        };
        let pixel = |p: [f64; 2]| [k.fx * p[0] + k.cx, k.fy * p[1] + k.cy];
        let pts = scene(&r, &t, 200, 7);
        let (mut p1, mut p2): (Vec<_>, Vec<_>) =
            pts.iter().map(|(a, b)| (pixel(*a), pixel(*b))).unzip();
        // Every fourth pair moved 30 pixels: a mover, or a lost track.
        for i in (0..200).step_by(4) {
            p2[i][0] += 30.0;
            p2[i][1] -= 20.0;
        }
        p1.truncate(200);
        let found = find(&p1, &p2, k, 0.999, 1.0, 1000).expect("a model");
        let truth = essential_of(&r, &t);
        assert!((found.e - truth).norm().min((found.e + truth).norm()) < 1e-6);
        let off = sampson_px(&truth, &p1, &p2, k);
        for (i, ok) in found.inlier.iter().enumerate() {
            // (A shift along a pair's epipolar line leaves it on the line: no outlier.)
            assert_eq!(*ok, i % 4 != 0 || off[i] < 1.0, "pair {i}");
        }
        assert!(found.inlier.iter().filter(|ok| !**ok).count() > 40);
        assert!(find(&p1[..4], &p2[..4], k, 0.999, 1.0, 1000).is_none());
    }

    #[test]
    fn opencv_finds_the_same_matrix_and_inliers() {
        use opencv::core::{Mat, Point2f, Vector};
        use opencv::prelude::*;
        // Varied scenes: turns and steps of several sizes and directions, lenses from wide to
        // narrow, 40 to 440 pairs, outlier shares from none to a half.
        let mut s = 99u64;
        let mut unit = move || {
            s = s
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (s >> 11) as f64 / (1u64 << 53) as f64
        };
        for case in 0..48 {
            // Half the cases with corners tracked to 0.3 px, half to 3 px, where which pairs
            // agree depends on which sample's model wins.
            let noise = if case % 2 == 0 { 0.3 } else { 3.0 };
            let r = Rotation3::from_euler_angles(
                0.1 * (unit() - 0.5),
                0.6 * (unit() - 0.5),
                0.1 * (unit() - 0.5),
            );
            let t = Vector3::new(unit() - 0.5, 0.3 * (unit() - 0.5), unit() - 0.3).normalize();
            let f = 250.0 + 500.0 * unit();
            let k = Intrinsics {
                fx: f,
                fy: f * (0.98 + 0.04 * unit()),
                cx: 320.0 + 10.0 * (unit() - 0.5),
                cy: 240.0 + 10.0 * (unit() - 0.5),
            };
            let n = 40 + (unit() * 400.0) as usize;
            let outliers = 0.5 * unit();
            let mut p1 = Vec::new();
            let mut p2 = Vec::new();
            for (a, b) in scene(&r, &t, n, case) {
                let bad = unit() < outliers;
                let jitter = |u: f64| noise * (u - 0.5);
                let shift = if bad {
                    [40.0 * unit() + 5.0, -30.0 * unit() - 5.0]
                } else {
                    [0.0; 2]
                };
                p1.push([k.fx * a[0] + k.cx, k.fy * a[1] + k.cy]);
                p2.push([
                    k.fx * b[0] + k.cx + jitter(unit()) + shift[0],
                    k.fy * b[1] + k.cy + jitter(unit()) + shift[1],
                ]);
            }
            // OpenCV takes single-precision corners, as the tracker has them.
            for p in p1.iter_mut().chain(p2.iter_mut()) {
                *p = [p[0] as f32 as f64, p[1] as f32 as f64];
            }
            let mine = find(&p1, &p2, k, 0.999, 1.0, 1000).expect("a model");
            let cv = |v: &[[f64; 2]]| -> Vector<Point2f> {
                v.iter()
                    .map(|p| Point2f::new(p[0] as f32, p[1] as f32))
                    .collect()
            };
            let km = Mat::from_slice_2d(&[[k.fx, 0.0, k.cx], [0.0, k.fy, k.cy], [0.0, 0.0, 1.0]])
                .unwrap();
            let mut mask = Mat::default();
            let e = opencv::calib3d::find_essential_mat(
                &cv(&p1),
                &cv(&p2),
                &km,
                opencv::calib3d::RANSAC,
                0.999,
                1.0,
                1000,
                &mut mask,
            )
            .unwrap();
            let theirs = Matrix3::from_fn(|i, j| *e.at_2d::<f64>(i as i32, j as i32).unwrap());
            let gap = (mine.e - theirs).norm().min((mine.e + theirs).norm());
            assert!(gap < 1e-6, "case {case}: {gap:e} apart");
            let truth = essential_of(&r, &t);
            let off = sampson_px(&truth, &p1, &p2, k);
            for i in 0..n {
                let theirs = *mask.at::<u8>(i as i32).unwrap() != 0;
                assert_eq!(mine.inlier[i], theirs, "case {case}, pair {i}");
            }
            // And it is the scene's motion: nearly all pairs on their true epipolar lines agree
            // with it, nearly all far from them do not. (Not all: RANSAC stops at the first
            // model good enough, unrefined.)
            if noise < 1.0 {
                let share = |pick: &dyn Fn(usize) -> bool, want: bool| {
                    let picked: Vec<usize> = (0..n).filter(|&i| pick(i)).collect();
                    let right = picked.iter().filter(|&&i| mine.inlier[i] == want).count();
                    if picked.is_empty() {
                        1.0
                    } else {
                        right as f64 / picked.len() as f64
                    }
                };
                assert!(share(&|i| off[i] < 0.5, true) > 0.9, "case {case}");
                assert!(share(&|i| off[i] > 3.0, false) > 0.9, "case {case}");
            }
        }
    }

    #[test]
    fn the_sample_count_follows_the_inlier_share() {
        // log(0.001) / log(1 - 0.5⁵) = 217.6: rounded.
        assert_eq!(iterations(0.999, 0.5, 1000), 218);
        assert_eq!(iterations(0.999, 0.5, 100), 100);
        assert_eq!(iterations(0.999, 0.8, 1000), 1000);
        assert_eq!(iterations(0.999, 0.0, 1000), 0);
    }
}
