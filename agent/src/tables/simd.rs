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
use super::{Cell, Cut, KernelTables, TABLE_CELLS};
use crate::sensing::simd::lanes;
use crate::sensing::Lanes;
use ringswarm_model::ring::{ccw, TAU};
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

#[target_feature(enable = "avx2")]
fn vector(l: &Lanes) -> __m256d {
    _mm256_setr_pd(l[0], l[1], l[2], l[3])
}

/// The cell at byte offset `at` of the table, without a bounds check: the check and the shift
/// per neighbour were 3 % of a tick's instructions (N = 10⁴, counted by valgrind).
///
/// # Safety
///
/// `at` must be 64·m for a cell index m ∈ [0, M − 1], i.e. the byte offset of a cell of
/// `cells`. [`add_avx2`] makes every offset from an index clamped as a float into [0, M − 1]
/// before it is truncated and shifted (the truncation of a value in that range is in it).
#[allow(unsafe_code)]
#[inline(always)]
unsafe fn cell(cells: &[Cell; TABLE_CELLS], at: usize) -> &Cell {
    debug_assert!(at.is_multiple_of(std::mem::size_of::<Cell>()) && at / 64 < TABLE_CELLS);
    // SAFETY: the caller guarantees `at` is the offset of a cell of `cells`, which the borrow
    // keeps alive.
    unsafe { &*cells.as_ptr().cast::<u8>().add(at).cast::<Cell>() }
}

// the one unsafe operation in it is the unchecked `cell` read, argued at the call
#[allow(unsafe_code)]
#[target_feature(enable = "avx2")]
fn add_avx2<const SPILL: bool>(t: &KernelTables, d: &[f64], x: &[f64], cut: Cut, sum: &mut Lanes) {
    let zero = _mm256_setzero_pd();
    let (pi, inv_h) = (_mm256_set1_pd(PI), _mm256_set1_pd(t.inv_h));
    let top = _mm256_set1_pd((TABLE_CELLS - 1) as f64);
    let (a, reach, tau) = (
        _mm256_set1_pd(cut.a),
        _mm256_set1_pd(t.support),
        _mm256_set1_pd(TAU),
    );
    let abs = _mm256_castsi256_pd(_mm256_set1_epi64x(i64::MAX));
    let cells = t.cells();
    let mut acc = vector(sum);
    // the step vectors [0, 0, 1{d_k > 0}, 0] of a quad, by its mask of d_k > 0: one row per
    // quad, each vector a memory operand of its subtraction (instead of a shuffle and a blend
    // per neighbour); behind an opaque reference, so the compiler reads whole vectors rather
    // than building them from the one lane it knows is not zero
    const fn steps() -> [[Lanes; 4]; 16] {
        let mut t = [[[0.0; 4]; 4]; 16];
        let mut m = 0;
        while m < 16 {
            let mut k = 0;
            while k < 4 {
                if m >> k & 1 == 1 {
                    t[m][k][2] = 1.0;
                }
                k += 1;
            }
            m += 1;
        }
        t
    }
    const STEPS: [[Lanes; 4]; 16] = steps();
    let steps = std::hint::black_box(&STEPS);
    // the first `len` (≤ 4) neighbours of the quad `dq` (positions `xq`, read with SPILL);
    // a macro, not a function: a `target_feature` function cannot be forced inline, and the
    // call (the running sum through memory) cost a third of the pass
    macro_rules! quad {
        ($dq:expr, $xq:expr, $len:expr) => {{
            let dq: [f64; 4] = $dq;
            let dv = _mm256_setr_pd(dq[0], dq[1], dq[2], dq[3]);
            let s = _mm256_mul_pd(_mm256_add_pd(dv, pi), inv_h);
            let m = _mm256_cvttpd_epi32(_mm256_min_pd(_mm256_max_pd(s, zero), top));
            let fr = lanes(_mm256_sub_pd(s, _mm256_cvtepi32_pd(m)));
            let step =
                &steps[_mm256_movemask_pd(_mm256_cmp_pd::<_CMP_GT_OQ>(dv, zero)) as usize & 15];
            // byte offsets of the cells (m·64: one shift for the four)
            let m = _mm_slli_epi32::<6>(m);
            let m = [
                _mm_extract_epi32::<0>(m) as u32 as usize,
                _mm_extract_epi32::<1>(m) as u32 as usize,
                _mm_extract_epi32::<2>(m) as u32 as usize,
                _mm_extract_epi32::<3>(m) as u32 as usize,
            ];
            // the lanes to spill: t = |a − d| within the kernel's reach of 0 or of 2π
            let near = if SPILL {
                let tt = _mm256_and_pd(_mm256_sub_pd(a, dv), abs);
                let near = _mm256_or_pd(
                    _mm256_cmp_pd::<_CMP_LT_OQ>(tt, reach),
                    _mm256_cmp_pd::<_CMP_LT_OQ>(_mm256_sub_pd(tau, tt), reach),
                );
                _mm256_movemask_pd(near)
            } else {
                0
            };
            let g = if SPILL && near != 0 {
                spill(t, cut.x_c, $xq)
            } else {
                [0.0; 4]
            };
            for k in 0..$len {
                // SAFETY: m[k] is 64·⌊clamp(s, 0, M − 1)⌋ (above; a NaN s clamps to 0, the
                // second operand `max_pd` returns), the offset of a cell
                let c = unsafe { cell(cells, m[k]) };
                let v = _mm256_add_pd(
                    vector(&c.v),
                    _mm256_mul_pd(vector(&c.dv), _mm256_set1_pd(fr[k])),
                );
                let mut l = _mm256_sub_pd(v, vector(&step[k]));
                if SPILL && (near >> k) & 1 == 1 {
                    l = _mm256_blend_pd::<0b1000>(l, _mm256_set1_pd(g[k]));
                }
                acc = _mm256_add_pd(acc, l);
            }
        }};
    }
    let quads = d.chunks_exact(4);
    let tail = quads.remainder();
    // without SPILL `x` is not read (the caller may pass `d` again)
    let xs = if SPILL { x } else { d };
    for (dq, xq) in quads.zip(xs.chunks_exact(4)) {
        quad!(
            [dq[0], dq[1], dq[2], dq[3]],
            [xq[0], xq[1], xq[2], xq[3]],
            4
        );
    }
    if !tail.is_empty() {
        let at = d.len() - tail.len();
        let pad =
            |v: &[f64]| -> [f64; 4] { std::array::from_fn(|k| v.get(k).copied().unwrap_or(0.0)) };
        let xt = xs.get(at..).unwrap_or(&[]);
        quad!(pad(tail), pad(xt), tail.len());
    }
    *sum = lanes(acc);
}

/// G(s_j) = [`KernelTables::cut_spill`](ccw(x_c, x_j)) for four positions: s = ccw(x_c, x_j)
/// branch-free where x_j − x_c ∈ [−2π, 2π) (every sound x_j and x_c), the CDF's index and
/// weights as vectors, its two nodes per lane read by index. The same operations per lane as
/// the scalar form; a quad with a position outside that range goes the scalar way.
#[target_feature(enable = "avx2")]
fn spill(t: &KernelTables, x_c: f64, x: [f64; 4]) -> [f64; 4] {
    let tau = _mm256_set1_pd(TAU);
    let zero = _mm256_setzero_pd();
    let one = _mm256_set1_pd(1.0);
    let dd = _mm256_sub_pd(_mm256_setr_pd(x[0], x[1], x[2], x[3]), _mm256_set1_pd(x_c));
    let fits = _mm256_and_pd(
        _mm256_cmp_pd::<_CMP_GE_OQ>(dd, _mm256_set1_pd(-TAU)),
        _mm256_cmp_pd::<_CMP_LT_OQ>(dd, tau),
    );
    if _mm256_movemask_pd(fits) != 0b1111 {
        return x.map(|x_j| t.cut_spill(ccw(x_c, x_j)));
    }
    // ccw: d if d ≥ 0; else r = d + 2π, and 0 if r rounds up to 2π
    let neg = _mm256_cmp_pd::<_CMP_LT_OQ>(dd, zero);
    let r = _mm256_add_pd(dd, tau);
    let r = _mm256_blendv_pd(r, zero, _mm256_cmp_pd::<_CMP_GE_OQ>(r, tau));
    let s = _mm256_blendv_pd(dd, r, neg);
    // cut_spill: C(−s) if s ≤ π, else C(2π − s) − 1
    let near_side = _mm256_cmp_pd::<_CMP_LE_OQ>(s, _mm256_set1_pd(PI));
    let z = _mm256_blendv_pd(
        _mm256_sub_pd(tau, s),
        _mm256_xor_pd(s, _mm256_set1_pd(-0.0)),
        near_side,
    );
    let off = _mm256_andnot_pd(near_side, one);
    // C(z): u = (z + π)/2π·M, 0 at or below 0, 1 at or above M, else linear between nodes
    let cells = (t.cdf_nodes().len() - 1) as f64;
    let u = _mm256_mul_pd(
        _mm256_div_pd(_mm256_add_pd(z, _mm256_set1_pd(PI)), tau),
        _mm256_set1_pd(cells),
    );
    let below = _mm256_cmp_pd::<_CMP_LE_OQ>(u, zero);
    let above = _mm256_cmp_pd::<_CMP_GE_OQ>(u, _mm256_set1_pd(cells));
    let i = _mm256_cvttpd_epi32(_mm256_min_pd(
        _mm256_max_pd(u, zero),
        _mm256_set1_pd(cells - 1.0),
    ));
    let fr = _mm256_sub_pd(u, _mm256_cvtepi32_pd(i));
    let nodes = t.cdf_nodes();
    let i = [
        _mm_extract_epi32::<0>(i) as usize,
        _mm_extract_epi32::<1>(i) as usize,
        _mm_extract_epi32::<2>(i) as usize,
        _mm_extract_epi32::<3>(i) as usize,
    ];
    let node = |k: usize, o: usize| nodes.get(i[k] + o).copied().unwrap_or(0.0);
    let c0 = _mm256_setr_pd(node(0, 0), node(1, 0), node(2, 0), node(3, 0));
    let c1 = _mm256_setr_pd(node(0, 1), node(1, 1), node(2, 1), node(3, 1));
    let c = _mm256_add_pd(
        _mm256_mul_pd(c0, _mm256_sub_pd(one, fr)),
        _mm256_mul_pd(c1, fr),
    );
    let c = _mm256_blendv_pd(_mm256_blendv_pd(c, one, above), zero, below);
    lanes(_mm256_sub_pd(c, off))
}
