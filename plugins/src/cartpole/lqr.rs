//! LQR for cartpole's supervisor: the zero-order-hold discretization of a linear model and the
//! gain from the discrete Riccati recursion, on 4 × 4 matrices.

/// A 4 × 4 matrix, row-major.
pub type M4 = [[f64; 4]; 4];

/// The product AB.
pub fn mul(a: &M4, b: &M4) -> M4 {
    let mut c = [[0.0; 4]; 4];
    for i in 0..4 {
        for j in 0..4 {
            c[i][j] = (0..4).map(|k| a[i][k] * b[k][j]).sum();
        }
    }
    c
}

/// The product Av.
pub fn mul_v(a: &M4, v: &[f64; 4]) -> [f64; 4] {
    let mut out = [0.0; 4];
    for i in 0..4 {
        out[i] = (0..4).map(|k| a[i][k] * v[k]).sum();
    }
    out
}

/// Aᵀ.
pub fn transpose(a: &M4) -> M4 {
    let mut t = [[0.0; 4]; 4];
    for i in 0..4 {
        for j in 0..4 {
            t[i][j] = a[j][i];
        }
    }
    t
}

/// The zero-order-hold discretization of (A, B) over `period` (series to 12 terms).
pub fn discretize(a: &M4, b: &[f64; 4], period: f64) -> (M4, [f64; 4]) {
    let mut ad = [[0.0; 4]; 4];
    let mut term = [[0.0; 4]; 4];
    for i in 0..4 {
        ad[i][i] = 1.0;
        term[i][i] = 1.0;
    }
    // Σ A^k h^(k+1)/(k+1)!, so that B_d = S·B and A_d = I + A·S.
    let mut s = [[0.0; 4]; 4];
    let mut power = term;
    let mut factor = period;
    for k in 0..12 {
        for i in 0..4 {
            for j in 0..4 {
                s[i][j] += power[i][j] * factor;
            }
        }
        power = mul(&power, a);
        factor *= period / (k + 2) as f64;
    }
    let as_ = mul(a, &s);
    for i in 0..4 {
        for j in 0..4 {
            ad[i][j] += as_[i][j];
        }
    }
    term = s;
    (ad, mul_v(&term, b))
}

/// The LQR gain K (u = −K s) of the discrete system (A, B) with costs diag(`q`) and `r`, from
/// the Riccati recursion iterated to convergence.
pub fn lqr_gain(a: &M4, b: &[f64; 4], q: [f64; 4], r: f64) -> [f64; 4] {
    let mut p = [[0.0; 4]; 4];
    for i in 0..4 {
        p[i][i] = q[i];
    }
    let at = transpose(a);
    let mut k = [0.0; 4];
    for _ in 0..10_000 {
        let pb = mul_v(&p, b);
        let bpb: f64 = (0..4).map(|i| b[i] * pb[i]).sum();
        // K = (R + BᵀPB)⁻¹ BᵀPA
        let pa = mul(&p, a);
        let mut next_k = [0.0; 4];
        for (j, kj) in next_k.iter_mut().enumerate() {
            *kj = (0..4).map(|i| b[i] * pa[i][j]).sum::<f64>() / (r + bpb);
        }
        // P = Q + AᵀPA − AᵀPB K
        let atpa = mul(&at, &pa);
        let atpb = mul_v(&at, &pb);
        let mut next = [[0.0; 4]; 4];
        for i in 0..4 {
            for j in 0..4 {
                next[i][j] = atpa[i][j] - atpb[i] * next_k[j] + if i == j { q[i] } else { 0.0 };
            }
        }
        let change: f64 =
            (0..4).flat_map(|i| (0..4).map(move |j| (i, j))).map(|(i, j)| (next[i][j] - p[i][j]).abs()).sum();
        p = next;
        k = next_k;
        if change < 1e-10 {
            break;
        }
    }
    k
}
