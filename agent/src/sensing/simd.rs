//! The filter of the fused pass on AVX2, four entries at a time, selected at run time (the
//! portable pass is the fallback). The same bits as the portable pass: every entry goes
//! through the same IEEE operations (d = wrap_near(x_i − x_j), the comparisons), only four
//! at once; the kept neighbours are compressed into the block buffer in entry order and the
//! law's term then runs over them one by one, exactly as in the portable pass. No FMA.
use super::{Filter, Kept, Lanes, Pass, Scan, BLOCK};
use ringswarm_proto::msg::SectorEntry;
use ringswarm_proto::ring::TAU;
use std::arch::x86_64::*;
use std::f64::consts::PI;

/// Whether this CPU runs [`pass`] (cached by `std` after the first call).
pub(super) fn available() -> bool {
    std::arch::is_x86_feature_detected!("avx2")
}

/// [`super::pass_scalar`] on AVX2, for an agent on the ring (`f.on_ring`).
#[allow(unsafe_code)]
pub(super) fn pass(
    f: &Filter,
    entries: &[SectorEntry],
    start: Lanes,
    term: &impl Fn(f64, f64) -> Lanes,
) -> Pass {
    debug_assert!(f.on_ring && available());
    // SAFETY: called only when `available()` found AVX2 on this CPU, the one feature
    // `pass_avx2` is compiled for; it reads memory only through safe references.
    unsafe { pass_avx2(f, entries, start, term) }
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

/// One entry as four 64-bit lanes [id | flags << 32, x, mass, v_world] (its memory layout:
/// one 32-byte load).
#[target_feature(enable = "avx2")]
fn row(e: &SectorEntry) -> __m256i {
    _mm256_setr_epi64x(
        i64::from(e.id) | (i64::from(e.flags) << 32),
        e.x.to_bits() as i64,
        e.mass,
        e.v_world.to_bits() as i64,
    )
}

#[target_feature(enable = "avx2")]
fn pass_avx2(
    f: &Filter,
    entries: &[SectorEntry],
    start: Lanes,
    term: &impl Fn(f64, f64) -> Lanes,
) -> Pass {
    let xi = _mm256_set1_pd(f.x_i);
    let (pi, npi, tau) = (_mm256_set1_pd(PI), _mm256_set1_pd(-PI), _mm256_set1_pd(TAU));
    let radius = _mm256_set1_pd(f.radius);
    let abs = _mm256_castsi256_pd(_mm256_set1_epi64x(i64::MAX));
    let zero = _mm256_setzero_pd();
    let inf = _mm256_set1_pd(f64::INFINITY);
    let me = _mm256_set1_epi64x(i64::from(f.me));
    let id_bits = _mm256_set1_epi64x(0xffff_ffff);
    // 0 ≤ n_j ≤ N as two signed comparisons: n_j > −1 and N + 1 > n_j
    let minus1 = _mm256_set1_epi64x(-1);
    let top1 = _mm256_set1_epi64x(f.top.min(i64::MAX as u64 - 1) as i64 + 1);
    let mut scan = Scan::new(start);
    let mut buf = Kept::new();
    // the nearest neighbour behind, lane by lane (each lane's first minimum), merged at the end
    let (mut best, mut best_at) = (inf, minus1);
    for (b, block) in entries.chunks(BLOCK).enumerate() {
        let base = b * BLOCK;
        let quads = block.chunks_exact(4);
        let tail = quads.remainder();
        let mut n = 0;
        for (q, c) in quads.enumerate() {
            let (r0, r1, r2, r3) = (row(&c[0]), row(&c[1]), row(&c[2]), row(&c[3]));
            // transpose: [id0 id1 n0 n1], [x0 x1 v0 v1], then across the halves
            let (t0, t1) = (_mm256_unpacklo_epi64(r0, r1), _mm256_unpackhi_epi64(r0, r1));
            let (t2, t3) = (_mm256_unpacklo_epi64(r2, r3), _mm256_unpackhi_epi64(r2, r3));
            let id = _mm256_and_si256(_mm256_permute2x128_si256::<0x20>(t0, t2), id_bits);
            let mass = _mm256_permute2x128_si256::<0x31>(t0, t2);
            let x = _mm256_castsi256_pd(_mm256_permute2x128_si256::<0x20>(t1, t3));
            // sound: x ∈ [−π, π) (ordered comparisons: NaN fails) and n_j ∈ 0..=N
            let on = _mm256_and_pd(
                _mm256_cmp_pd::<_CMP_GE_OQ>(x, npi),
                _mm256_cmp_pd::<_CMP_LT_OQ>(x, pi),
            );
            let mass_ok = _mm256_and_si256(
                _mm256_cmpgt_epi64(mass, minus1),
                _mm256_cmpgt_epi64(top1, mass),
            );
            let sound = _mm256_and_pd(on, _mm256_castsi256_pd(mass_ok));
            let own = _mm256_castsi256_pd(_mm256_cmpeq_epi64(id, me));
            // d = wrap_near(x_i − x_j)
            let z = _mm256_sub_pd(xi, x);
            let up = _mm256_blendv_pd(
                z,
                _mm256_add_pd(z, tau),
                _mm256_cmp_pd::<_CMP_LT_OQ>(z, npi),
            );
            let d = _mm256_blendv_pd(
                up,
                _mm256_sub_pd(z, tau),
                _mm256_cmp_pd::<_CMP_GE_OQ>(z, pi),
            );
            let near = _mm256_cmp_pd::<_CMP_LE_OQ>(_mm256_and_pd(d, abs), radius);
            let keep = _mm256_andnot_pd(own, _mm256_and_pd(sound, near));
            let bad = _mm256_andnot_pd(sound, _mm256_andnot_pd(own, _mm256_castsi256_pd(minus1)));
            scan.refused += _mm256_movemask_pd(bad).count_ones() as usize;
            // behind: kept with d > 0; strictly nearer than the lane's best so far
            let behind = _mm256_and_pd(keep, _mm256_cmp_pd::<_CMP_GT_OQ>(d, zero));
            let cand = _mm256_blendv_pd(inf, d, behind);
            let nearer = _mm256_cmp_pd::<_CMP_LT_OQ>(cand, best);
            best = _mm256_blendv_pd(best, cand, nearer);
            let at = (base + 4 * q) as i64;
            let at = _mm256_setr_epi64x(at, at + 1, at + 2, at + 3);
            best_at = _mm256_castpd_si256(_mm256_blendv_pd(
                _mm256_castsi256_pd(best_at),
                _mm256_castsi256_pd(at),
                nearer,
            ));
            // compress the kept neighbours, in order (n < BLOCK throughout)
            let m = _mm256_movemask_pd(keep) as usize;
            for (l, (dl, xl)) in lanes(d).into_iter().zip(lanes(x)).enumerate() {
                buf.put(n, dl, xl);
                n += (m >> l) & 1;
            }
        }
        n = scan.filter::<true>(f, tail, base + block.len() - tail.len(), &mut buf, n);
        scan.len += n;
        scan.add_terms(&buf, n, term);
    }
    // the lanes' firsts and the tail's: the nearest, the earliest of equals
    let at = lanes(_mm256_castsi256_pd(best_at)).map(|v| v.to_bits() as i64);
    for (d, at) in lanes(best).into_iter().zip(at) {
        if at >= 0 {
            let at = at as usize;
            if d < scan.left_d || (d == scan.left_d && at < scan.left) {
                scan.left_d = d;
                scan.left = at;
            }
        }
    }
    scan.finish()
}
