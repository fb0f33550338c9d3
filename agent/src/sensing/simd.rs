//! The filter of the fused pass on AVX2, four entries at a time, selected at run time (the
//! portable pass is the fallback). The same bits as the portable pass: every entry goes
//! through the same IEEE operations (d = wrap_near(x_i − x_j), the comparisons), only four
//! at once; the kept neighbours are compressed into the block buffer in entry order and the
//! law's term then runs over them one by one, exactly as in the portable pass. No FMA.
use super::{Filter, Kept, Lanes, Pass, Scan, Term, BLOCK, SLOTS};
use ringswarm_proto::msg::SectorEntry;
use ringswarm_proto::ring::TAU;
use std::arch::x86_64::*;
use std::f64::consts::PI;

/// Whether this CPU runs [`pass`] (cached by `std` after the first call).
pub(super) fn available() -> bool {
    std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("popcnt")
}

/// [`super::pass_scalar`] on AVX2, for an agent on the ring (`f.on_ring`).
#[allow(unsafe_code)]
pub(super) fn pass(f: &Filter, entries: &[SectorEntry], start: Lanes, term: &impl Term) -> Pass {
    debug_assert!(f.on_ring && available());
    // SAFETY: called only when `available()` found AVX2 and POPCNT on this CPU, the features
    // `pass_avx2` is compiled for; it reads memory only through safe references.
    unsafe { pass_avx2(f, entries, start, term) }
}

/// The four lanes of a vector (also the law's term's, `tables::simd`).
#[target_feature(enable = "avx2")]
pub(crate) fn lanes(v: __m256d) -> [f64; 4] {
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

/// The 32-bit lane permutation that moves the 64-bit lanes set in `mask` to the front, in
/// order (the rest follow, unused). A row is 8 bytes, widened to the 8 indices by one
/// `vpmovzxbd` from memory (an index scaled by 8: no shift, no 32-byte row).
#[target_feature(enable = "avx2")]
fn compress(mask: usize) -> __m256i {
    const fn table() -> [u64; 16] {
        let mut t = [0; 16];
        let mut m = 0;
        while m < 16 {
            let (mut at, mut lane) = (0, 0);
            let mut row = [0u8; 8];
            while lane < 4 {
                if m >> lane & 1 == 1 {
                    row[2 * at] = 2 * lane as u8;
                    row[2 * at + 1] = 2 * lane as u8 + 1;
                    at += 1;
                }
                lane += 1;
            }
            t[m] = u64::from_le_bytes(row);
            m += 1;
        }
        t
    }
    const TABLE: [u64; 16] = table();
    _mm256_cvtepu8_epi32(_mm_cvtsi64_si128(TABLE[mask & 15] as i64))
}

/// Writes the four lanes of `v` to slots `at % BLOCK..` of `slots` (the caller's `at` is
/// below [`BLOCK`]; the modulo is one `and` and leaves no bounds check).
#[allow(unsafe_code)]
#[target_feature(enable = "avx2")]
fn store(slots: &mut [f64; SLOTS], at: usize, v: __m256i) {
    let at = at % BLOCK;
    let dst = &mut slots[at..at + 4];
    // SAFETY: `dst` is four f64 (32 bytes) of a live, exclusively borrowed array; the store is
    // unaligned.
    unsafe { _mm256_storeu_si256(dst.as_mut_ptr().cast::<__m256i>(), v) }
}

#[target_feature(enable = "avx2,popcnt")]
fn pass_avx2<T: Term>(f: &Filter, entries: &[SectorEntry], start: Lanes, term: &T) -> Pass {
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
    // per lane: −(entries that are sound or the own one), over the quads (the refused are the rest)
    let mut counted = _mm256_setzero_si256();
    let mut quad_entries = 0;
    for (b, block) in entries.chunks(BLOCK).enumerate() {
        let base = b * BLOCK;
        let quads = block.chunks_exact(4);
        let tail = quads.remainder();
        quad_entries += block.len() - tail.len();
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
            let om = _mm256_movemask_pd(own) as u32;
            if om != 0 && scan.own == usize::MAX {
                scan.own = base + 4 * q + om.trailing_zeros() as usize;
            }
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
            counted = _mm256_add_epi64(counted, _mm256_castpd_si256(_mm256_or_pd(sound, own)));
            // behind: kept with d > 0; strictly nearer than the lane's best so far
            // (a lane's running minimum is rarely beaten: a branch, not blends on every quad)
            let behind = _mm256_and_pd(keep, _mm256_cmp_pd::<_CMP_GT_OQ>(d, zero));
            let nearer = _mm256_and_pd(behind, _mm256_cmp_pd::<_CMP_LT_OQ>(d, best));
            if _mm256_movemask_pd(nearer) != 0 {
                best = _mm256_blendv_pd(best, d, nearer);
                let at = (base + 4 * q) as i64;
                let at = _mm256_setr_epi64x(at, at + 1, at + 2, at + 3);
                best_at = _mm256_castpd_si256(_mm256_blendv_pd(
                    _mm256_castsi256_pd(best_at),
                    _mm256_castsi256_pd(at),
                    nearer,
                ));
            }
            // compress the kept neighbours, in order: n ≤ 4q, so slots n..n + 4 are in the block
            let m = _mm256_movemask_pd(keep) as usize;
            let p = compress(m);
            debug_assert!(n <= BLOCK - 4);
            store(
                &mut buf.d,
                n,
                _mm256_permutevar8x32_epi32(_mm256_castpd_si256(d), p),
            );
            if T::READS_X {
                store(
                    &mut buf.x,
                    n,
                    _mm256_permutevar8x32_epi32(_mm256_castpd_si256(x), p),
                );
            }
            n += m.count_ones() as usize;
        }
        n = scan.filter::<true>(f, tail, base + block.len() - tail.len(), &mut buf, n);
        scan.len += n;
        scan.add_terms(&buf, n, term);
    }
    let counted: i64 = lanes(_mm256_castsi256_pd(counted))
        .into_iter()
        .map(|v| v.to_bits() as i64)
        .sum();
    scan.refused += quad_entries - (-counted) as usize;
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
