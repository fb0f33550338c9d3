//! The filter of the fused pass on AVX2, four entries at a time, selected at run time (the
//! portable pass is the fallback). The same bits as the portable pass: every entry goes
//! through the same IEEE operations (d = wrap_near(x_i − x_j), the comparisons), only four
//! at once; the kept neighbours are compressed into the block buffer in entry order and the
//! law's term then runs over them one by one, exactly as in the portable pass. No FMA.
use super::{Filter, Kept, Lanes, Pass, Scan, Term, BLOCK, SLOTS};
use ringswarm_model::ring::TAU;
use ringswarm_proto::msg::SectorEntry;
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

/// Half the 64-bit lanes of entries `a` and `b`: [id_a | flags_a << 32, x_a, id_b | .., x_b]
/// (their first 16 bytes: one 16-byte load and one 16-byte insert).
#[target_feature(enable = "avx2")]
fn heads(a: &SectorEntry, b: &SectorEntry) -> __m256i {
    let id = |e: &SectorEntry| i64::from(e.id) | (i64::from(e.flags) << 32);
    _mm256_setr_epi64x(id(a), a.x.to_bits() as i64, id(b), b.x.to_bits() as i64)
}

/// The other half: [mass_a, v_world_a, mass_b, v_world_b] (their last 16 bytes).
#[target_feature(enable = "avx2")]
fn tails(a: &SectorEntry, b: &SectorEntry) -> __m256i {
    _mm256_setr_epi64x(
        a.mass,
        a.v_world.to_bits() as i64,
        b.mass,
        b.v_world.to_bits() as i64,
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
    // the constants as opaque values: kept in registers or spilled once and then read as
    // memory operands, not broadcast again from the constant pool on every quad
    let splat = |v: f64| _mm256_set1_pd(std::hint::black_box(v));
    let xi = _mm256_set1_pd(f.x_i);
    let (pi, npi) = (splat(PI), splat(-PI));
    let (tau, ntau) = (splat(TAU), splat(-TAU));
    let radius = _mm256_set1_pd(f.radius);
    let abs = splat(f64::from_bits(i64::MAX as u64));
    let zero = _mm256_setzero_pd();
    let inf = _mm256_set1_pd(f64::INFINITY);
    // the id in both halves of a 64-bit lane (see `ids` below)
    let me = _mm256_set1_epi32(f.me as i32);
    // 0 ≤ n_j ≤ N, unsigned (as the portable pass): one signed comparison with the signs flipped
    let sign = _mm256_castpd_si256(splat(f64::from_bits(1 << 63)));
    let top = _mm256_set1_epi64x((f.top ^ (1 << 63)) as i64);
    let mut scan = Scan::new(start);
    let mut buf = Kept::new();
    // the nearest neighbour behind, lane by lane (each lane's first minimum, and the first
    // entry of its quad: the entry is that + the lane), merged at the end
    let (mut best, mut best_at) = (inf, _mm256_set1_epi64x(-1));
    // per lane: −(sound entries), over the quads; and the unsound own entries (the refused are
    // the rest)
    let mut counted = _mm256_setzero_si256();
    let mut own_unsound = 0;
    let mut quad_entries = 0;
    for (b, block) in entries.chunks(BLOCK).enumerate() {
        let base = b * BLOCK;
        let quads = block.chunks_exact(4);
        let tail = quads.remainder();
        quad_entries += block.len() - tail.len();
        let mut n = 0;
        for (q, c) in quads.enumerate() {
            // transpose: [id0 x0 | id2 x2] and [id1 x1 | id3 x3] interleave to the ids and
            // the positions, [n0 v0 | n2 v2] and [n1 v1 | n3 v3] to the mass coordinates
            let (h0, h1) = (heads(&c[0], &c[2]), heads(&c[1], &c[3]));
            let (t0, t1) = (tails(&c[0], &c[2]), tails(&c[1], &c[3]));
            let x = _mm256_castsi256_pd(_mm256_unpackhi_epi64(h0, h1));
            let mass = _mm256_unpacklo_epi64(t0, t1);
            // the 32-bit ids, each twice in its 64-bit lane: [id0 id0 id1 id1 | id2 .. id3]
            let ids = _mm256_castps_si256(_mm256_shuffle_ps::<0>(
                _mm256_castsi256_ps(h0),
                _mm256_castsi256_ps(h1),
            ));
            let own = _mm256_castsi256_pd(_mm256_cmpeq_epi32(ids, me));
            // sound: x ∈ [−π, π) (ordered comparisons: NaN fails) and n_j ∈ 0..=N
            let on = _mm256_and_pd(
                _mm256_cmp_pd::<_CMP_GE_OQ>(x, npi),
                _mm256_cmp_pd::<_CMP_LT_OQ>(x, pi),
            );
            let over = _mm256_cmpgt_epi64(_mm256_xor_si256(mass, sign), top);
            let sound = _mm256_andnot_pd(_mm256_castsi256_pd(over), on);
            // d = wrap_near(x_i − x_j) = z − c, c = 2π if z ≥ π, −2π if z < −π, else +0:
            // z − 2π, z − (−2π) = z + 2π and z − 0 = z are wrap_near's bits
            let z = _mm256_sub_pd(xi, x);
            let c = _mm256_blendv_pd(
                _mm256_and_pd(_mm256_cmp_pd::<_CMP_GE_OQ>(z, pi), tau),
                ntau,
                _mm256_cmp_pd::<_CMP_LT_OQ>(z, npi),
            );
            let d = _mm256_sub_pd(z, c);
            let near = _mm256_cmp_pd::<_CMP_LE_OQ>(_mm256_and_pd(d, abs), radius);
            let keep = _mm256_andnot_pd(own, _mm256_and_pd(sound, near));
            counted = _mm256_add_epi64(counted, _mm256_castpd_si256(sound));
            // behind: kept with d > 0; strictly nearer than the lane's best so far. A lane's
            // running minimum is beaten while the entries approach i from behind (ids mostly
            // follow positions: about 28 % of quads at N = 2000, in runs the branch predictor
            // follows), and the own entry is in one quad: one branch for both, not blends on
            // every quad
            let nearer = _mm256_and_pd(
                keep,
                _mm256_and_pd(
                    _mm256_cmp_pd::<_CMP_GT_OQ>(d, zero),
                    _mm256_cmp_pd::<_CMP_LT_OQ>(d, best),
                ),
            );
            let rare = _mm256_or_pd(nearer, own);
            if _mm256_testz_pd(rare, rare) == 0 {
                let at = base + 4 * q;
                let om = _mm256_movemask_pd(own) as u32;
                if om != 0 {
                    if scan.own == usize::MAX {
                        scan.own = at + om.trailing_zeros() as usize;
                    }
                    own_unsound += (om & !(_mm256_movemask_pd(sound) as u32)).count_ones();
                }
                best = _mm256_blendv_pd(best, d, nearer);
                best_at = _mm256_castpd_si256(_mm256_blendv_pd(
                    _mm256_castsi256_pd(best_at),
                    _mm256_castsi256_pd(_mm256_set1_epi64x(at as i64)),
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
    scan.refused += quad_entries - (-counted) as usize - own_unsound as usize;
    // the lanes' firsts and the tail's: the nearest, the earliest of equals
    let at = lanes(_mm256_castsi256_pd(best_at)).map(|v| v.to_bits() as i64);
    for (lane, (d, at)) in lanes(best).into_iter().zip(at).enumerate() {
        if at >= 0 {
            let at = at as usize + lane;
            if d < scan.left_d || (d == scan.left_d && at < scan.left) {
                scan.left_d = d;
                scan.left = at;
            }
        }
    }
    scan.finish()
}
