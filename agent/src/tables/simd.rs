//! The law's term over one block of kept neighbours on AVX2, selected at run time (the scalar
//! loop is the fallback). Four neighbours' table indices at once: s = (d + π)/h, m = ⌊s⌋
//! clamped into the table, s − m; then per neighbour its cell's lanes [K, F, C, 0] as one
//! vector, v_m + dv_m·(s − m) − [0, 0, 1{d > 0}, 0], added to the running lanes in order.
//! Every lane sees the IEEE operations of [`KernelTables::lanes`], in the same order, and no
//! FMA, so the sums have the scalar loop's bits.
//!
//! The index: the scalar form truncates s to an integer and clamps it into 0..M; here s is
//! clamped into [0, M − 1] first (`max` then `min`, both returning the bound for NaN, as the
//! scalar cast does: NaN → 0) and then truncated, which is the same index for every s.
use super::{Cut, KernelTables, TABLE_CELLS};
use crate::sensing::Lanes;
use ringswarm_proto::ring::{ccw, TAU};
use std::arch::x86_64::*;
use std::f64::consts::PI;

/// Whether this CPU runs [`add`] (cached by `std` after the first call).
#[inline]
pub(super) fn available() -> bool {
    std::arch::is_x86_feature_detected!("avx2")
}

/// `sum` += Σ_k term(d_k, x_k) in order: [`KernelTables::lanes`], or with `SPILL`
/// [`KernelTables::lanes_cut`] (then `x` holds the x_j; without, it is not read).
#[allow(unsafe_code)]
#[inline]
pub(super) fn add<const SPILL: bool>(
    t: &KernelTables,
    d: &[f64],
    x: &[f64],
    cut: Cut,
    sum: &mut Lanes,
) {
    debug_assert!(available());
    // SAFETY: called only when `available()` found AVX2 on this CPU, the one feature
    // `add_avx2` is compiled for; it reads memory only through safe references.
    unsafe { add_avx2::<SPILL>(t, d, x, cut, sum) }
}

/// The four lanes of a vector.
#[target_feature(enable = "avx2")]
fn lanes(v: __m256d) -> [f64; 4] {
    let lo = _mm256_castpd256_pd128(v);
    let hi = _mm256_extractf128_pd::<1>(v);
    [
        _mm_cvtsd_f64(lo),
        _mm_cvtsd_f64(_mm_unpackhi_pd(lo, lo)),
        _mm_cvtsd_f64(hi),
        _mm_cvtsd_f64(_mm_unpackhi_pd(hi, hi)),
    ]
}

#[target_feature(enable = "avx2")]
fn vector(l: &Lanes) -> __m256d {
    _mm256_setr_pd(l[0], l[1], l[2], l[3])
}

#[target_feature(enable = "avx2")]
fn add_avx2<const SPILL: bool>(t: &KernelTables, d: &[f64], x: &[f64], cut: Cut, sum: &mut Lanes) {
    let mut acc = vector(sum);
    let quads = d.chunks_exact(4);
    let tail = quads.remainder();
    let xs = |q: usize| -> [f64; 4] {
        if SPILL {
            std::array::from_fn(|k| x.get(4 * q + k).copied().unwrap_or(0.0))
        } else {
            [0.0; 4]
        }
    };
    let mut q = 0;
    for dq in quads {
        acc = quad::<SPILL>(t, [dq[0], dq[1], dq[2], dq[3]], xs(q), 4, cut, acc);
        q += 1;
    }
    if !tail.is_empty() {
        let dq = std::array::from_fn(|k| tail.get(k).copied().unwrap_or(0.0));
        acc = quad::<SPILL>(t, dq, xs(q), tail.len(), cut, acc);
    }
    *sum = lanes(acc);
}

/// The first `len` (≤ 4) of the neighbours `d` (positions `x`, read with `SPILL`) into `acc`.
#[target_feature(enable = "avx2")]
#[inline]
fn quad<const SPILL: bool>(
    t: &KernelTables,
    d: [f64; 4],
    x: [f64; 4],
    len: usize,
    cut: Cut,
    mut acc: __m256d,
) -> __m256d {
    let dv = _mm256_setr_pd(d[0], d[1], d[2], d[3]);
    let zero = _mm256_setzero_pd();
    let s = _mm256_mul_pd(
        _mm256_add_pd(dv, _mm256_set1_pd(PI)),
        _mm256_set1_pd(t.inv_h),
    );
    let top = _mm256_set1_pd((TABLE_CELLS - 1) as f64);
    let m = _mm256_cvttpd_epi32(_mm256_min_pd(_mm256_max_pd(s, zero), top));
    let fr = lanes(_mm256_sub_pd(s, _mm256_cvtepi32_pd(m)));
    let step = lanes(_mm256_and_pd(
        _mm256_cmp_pd::<_CMP_GT_OQ>(dv, zero),
        _mm256_set1_pd(1.0),
    ));
    let m = [
        _mm_extract_epi32::<0>(m),
        _mm_extract_epi32::<1>(m),
        _mm_extract_epi32::<2>(m),
        _mm_extract_epi32::<3>(m),
    ];
    // the lanes to spill: t = |a − d| within the kernel's reach of 0 or of 2π
    let near = if SPILL {
        let reach = _mm256_set1_pd(t.support);
        let abs = _mm256_castsi256_pd(_mm256_set1_epi64x(i64::MAX));
        let tt = _mm256_and_pd(_mm256_sub_pd(_mm256_set1_pd(cut.a), dv), abs);
        let near = _mm256_or_pd(
            _mm256_cmp_pd::<_CMP_LT_OQ>(tt, reach),
            _mm256_cmp_pd::<_CMP_LT_OQ>(_mm256_sub_pd(_mm256_set1_pd(TAU), tt), reach),
        );
        _mm256_movemask_pd(near)
    } else {
        0
    };
    let h_lane = _mm256_castsi256_pd(_mm256_setr_epi64x(0, 0, -1, 0));
    for k in 0..len.min(4) {
        // m ∈ [0, M − 1]: the mask only spares the bounds check
        let c = &t.cells[m[k] as usize & (TABLE_CELLS - 1)];
        let v = _mm256_add_pd(
            vector(&c.v),
            _mm256_mul_pd(vector(&c.dv), _mm256_set1_pd(fr[k])),
        );
        let mut l = _mm256_sub_pd(v, _mm256_and_pd(h_lane, _mm256_set1_pd(step[k])));
        if SPILL && (near >> k) & 1 == 1 {
            let g = t.cut_spill(ccw(cut.x_c, x[k]));
            l = _mm256_blend_pd::<0b1000>(l, _mm256_set1_pd(g));
        }
        acc = _mm256_add_pd(acc, l);
    }
    acc
}
