//! What an agent's sensors report: its own entry (for the plant) and the neighbours within r_s
//! (for the law), and nothing else (ARCHITECTURE.md, "What each process may know").
//!
//! A [`Sensor`] owns r_s and is the only way to obtain a [`Neighbourhood`]: a view of the
//! world's sector entries that lets through only sound entries (finite position on the ring, a
//! mass coordinate in 0..=N) other than the agent's own, with |d_ij| ≤ r_s. The own entry is
//! split off by [`Sensor::own`] (its world velocity is nature's, read by the plant only, and
//! never reaches the law). The law's input is therefore local by construction.
//!
//! The law's sums are taken in the sensing pass itself ([`Sensor::sense`]): block by block
//! (64 entries), the sensor computes d_ij = wrap(x_i − x_j) and the neighbour test of every
//! entry (four at a time on AVX2), compresses the kept (d_ij, x_j) into a stack buffer, and
//! hands only those to the law's term, whose values it sums lane-wise in canonical order. No
//! per-agent or per-thread neighbour storage exists, and the law never sees an entry beyond
//! r_s: the view and the term only ever receive neighbours.
use ringswarm_model::ring::{dist, TAU};
use ringswarm_proto::msg::SectorEntry;
use std::f64::consts::PI;

/// Four sums a fused pass keeps, lane by lane, over the neighbours in canonical order: each
/// lane is one sequential sum (lane-wise additions are the bits of four scalar sums).
pub type Lanes = [f64; 4];

/// What the fused pass sums per neighbour: lanes of a function of (d_ij, x_j). Any
/// `Fn(f64, f64) -> Lanes` is one; the law's table terms also sum a whole block at once
/// ([`Term::add_block`], vectorised), with the bits of the one-by-one sum.
pub trait Term {
    /// Whether the term reads x_j (if not, the pass need not keep the positions).
    const READS_X: bool = true;

    /// The lanes of neighbour j at offset d = d_ij and position x = x_j.
    fn at(&self, d: f64, x: f64) -> Lanes;

    /// `sum` += Σ_k at(d_k, x_k), k in order, lane by lane (one sequential sum per lane).
    #[inline(always)]
    fn add_block(&self, d: &[f64], x: &[f64], sum: &mut Lanes) {
        for (&d, &x) in d.iter().zip(x) {
            for (s, t) in sum.iter_mut().zip(self.at(d, x)) {
                *s += t;
            }
        }
    }
}

impl<F: Fn(f64, f64) -> Lanes> Term for F {
    #[inline(always)]
    fn at(&self, d: f64, x: f64) -> Lanes {
        self(d, x)
    }
}

/// One sensed neighbour j ≠ i.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Neighbour {
    pub id: u32,
    /// x_j.
    pub x: f64,
    /// d_ij = wrap(x_i − x_j).
    pub d: f64,
    /// j's published mass-coordinate estimate.
    pub mass: i64,
}

/// Which entries are neighbours of agent `me` at x_i.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Filter {
    x_i: f64,
    radius: f64,
    me: u32,
    /// N (a mass coordinate is sound iff 0 ≤ n_j ≤ N, one unsigned comparison).
    top: u64,
    /// x_i ∈ [−π, π): then |x_i − x_j| < 2π for every sound x_j and [`wrap_near`] applies.
    on_ring: bool,
}

impl Filter {
    /// x_j ∈ [−π, π) (which also refuses NaN and ±∞) and n_j ∈ 0..=N; non-short-circuit, so
    /// one test and no branch per condition.
    #[inline(always)]
    fn sound(&self, e: &SectorEntry) -> bool {
        (e.x >= -PI) & (e.x < PI) & ((e.mass as u64) <= self.top)
    }

    /// d_ij = wrap(x_i − x_j), and whether j is a neighbour: sound, |d_ij| ≤ r_s and j ≠ i.
    /// `ON_RING` is [`Filter::on_ring`], a constant of the loop (see [`wrap_near`]).
    #[inline(always)]
    fn offset<const ON_RING: bool>(&self, e: &SectorEntry) -> (f64, bool) {
        let d = if ON_RING {
            wrap_near(self.x_i - e.x)
        } else {
            dist(self.x_i, e.x)
        };
        let keep = self.sound(e) & (d.abs() <= self.radius) & (e.id != self.me);
        (d, keep)
    }

    fn neighbour(&self, e: &SectorEntry) -> Option<Neighbour> {
        let (d, keep) = if self.on_ring {
            self.offset::<true>(e)
        } else {
            self.offset::<false>(e)
        };
        keep.then_some(Neighbour {
            id: e.id,
            x: e.x,
            d,
            mass: e.mass,
        })
    }
}

/// [`ringswarm_model::ring::wrap`] for |z| < 2π without a branch: z − 2π if z ≥ π, z + 2π if
/// z < −π, else z. The same bits as `wrap` there: for z ∈ [π, 2π) both compute z − 2π, which is
/// ≥ −π (2π = 2·π exactly) and < 0, so `wrap`'s further clamps do nothing; for z ∈ (−2π, −π)
/// both compute z + 2π, exact by Sterbenz's lemma (π ≤ |z| ≤ 2π), hence < π.
#[inline(always)]
fn wrap_near(z: f64) -> f64 {
    let up = if z < -PI { z + TAU } else { z };
    if z >= PI {
        z - TAU
    } else {
        up
    }
}

/// What one pass over the entries found.
struct Pass {
    sum: Lanes,
    len: usize,
    /// Entry index of the nearest neighbour behind i (smallest d_ij > 0, the first of equals).
    left: Option<usize>,
    /// Unsound entries other than the own one.
    refused: usize,
    /// Entry index of the first entry with the agent's id (sound or not).
    own: Option<usize>,
}

/// Entries filtered per block: their kept offsets wait in a stack buffer (L1) for the term.
const BLOCK: usize = 64;

/// Slots of a [`Kept`] buffer: a block and 4 spare ones, so a write of four lanes at any slot
/// n % [`BLOCK`] stays inside (the AVX2 filter's compress: no clamp, no bounds check).
const SLOTS: usize = BLOCK + 4;

/// A block's kept neighbours (d_ij, x_j), compressed, in entry order (in the first
/// [`BLOCK`] slots; the spare ones are never read).
struct Kept {
    d: [f64; SLOTS],
    x: [f64; SLOTS],
}

impl Kept {
    fn new() -> Self {
        Self {
            d: [0.0; SLOTS],
            x: [0.0; SLOTS],
        }
    }

    /// Writes slot `n` (< BLOCK; the modulo only spares the bounds check).
    #[inline(always)]
    fn put(&mut self, n: usize, d: f64, x: f64) {
        self.d[n % BLOCK] = d;
        self.x[n % BLOCK] = x;
    }
}

/// The running state of a pass between blocks.
struct Scan {
    sum: Lanes,
    len: usize,
    left: usize,
    left_d: f64,
    refused: usize,
    own: usize,
}

impl Scan {
    fn new(start: Lanes) -> Self {
        Self {
            sum: start,
            len: 0,
            left: usize::MAX,
            left_d: f64::INFINITY,
            refused: 0,
            own: usize::MAX,
        }
    }

    /// The term of every kept neighbour (d_ij, x_j), in order, into the lane sums.
    #[inline(always)]
    fn add_terms(&mut self, kept: &Kept, n: usize, term: &impl Term) {
        term.add_block(&kept.d[..n], &kept.x[..n], &mut self.sum);
    }

    /// Filters `entries` (entry indices from `base`) one by one: the kept offsets compressed
    /// into `buf` after its first `n` (written unconditionally, the count advancing by
    /// whether it was kept: no branch), the nearest one behind and the refused ones on the
    /// way. Returns the new count (`n` + how many were kept; `n + entries.len()` ≤ [`BLOCK`]).
    #[inline(always)]
    fn filter<const ON_RING: bool>(
        &mut self,
        f: &Filter,
        entries: &[SectorEntry],
        base: usize,
        buf: &mut Kept,
        mut n: usize,
    ) -> usize {
        for (k, e) in entries.iter().enumerate() {
            let (d, keep) = f.offset::<ON_RING>(e);
            buf.put(n, d, e.x);
            n += usize::from(keep);
            let nearer = keep & (d > 0.0) & (d < self.left_d);
            self.left_d = if nearer { d } else { self.left_d };
            self.left = if nearer { base + k } else { self.left };
            self.refused += usize::from(!f.sound(e) & (e.id != f.me));
            let first_own = (e.id == f.me) & (self.own == usize::MAX);
            self.own = if first_own { base + k } else { self.own };
        }
        n
    }

    fn finish(self) -> Pass {
        Pass {
            sum: self.sum,
            len: self.len,
            left: (self.left != usize::MAX).then_some(self.left),
            refused: self.refused,
            own: (self.own != usize::MAX).then_some(self.own),
        }
    }
}

/// The fused pass, portable: block by block, the filter ([`Scan::filter`]) then the law's
/// term over the block's kept neighbours only, lane-wise in entry (canonical) order.
#[inline(always)]
fn pass_scalar<const ON_RING: bool>(
    f: &Filter,
    entries: &[SectorEntry],
    start: Lanes,
    term: &impl Term,
) -> Pass {
    let mut scan = Scan::new(start);
    let mut buf = Kept::new();
    for (b, block) in entries.chunks(BLOCK).enumerate() {
        let n = scan.filter::<ON_RING>(f, block, b * BLOCK, &mut buf, 0);
        scan.len += n;
        scan.add_terms(&buf, n, term);
    }
    scan.finish()
}

fn run_pass(f: &Filter, entries: &[SectorEntry], start: Lanes, term: &impl Term) -> Pass {
    #[cfg(target_arch = "x86_64")]
    if f.on_ring && simd::available() {
        return simd::pass(f, entries, start, term);
    }
    if f.on_ring {
        pass_scalar::<true>(f, entries, start, term)
    } else {
        pass_scalar::<false>(f, entries, start, term)
    }
}

#[cfg(target_arch = "x86_64")]
pub(crate) mod simd;

/// The neighbours within r_s of the agent: a filtered view of the tick's sector entries, in
/// their order (ascending sector, then id: canonical, so every engine sums in the same order).
/// Obtained only from a [`Sensor`]; it stores no copy of anything, so it costs nothing per
/// entry beyond the pass that made it.
#[derive(Debug, Clone, Copy)]
pub struct Neighbourhood<'a> {
    filter: Filter,
    entries: &'a [SectorEntry],
    len: usize,
    left: Option<usize>,
    /// Where the agent's own entry is in `entries` (for [`Sensor::own_in`]).
    own: Option<usize>,
}

impl PartialEq for Neighbourhood<'_> {
    /// Equal when they hold the same neighbours with the same radius.
    fn eq(&self, other: &Self) -> bool {
        self.filter.radius == other.filter.radius
            && self.left() == other.left()
            && self.iter().eq(other.iter())
    }
}

impl<'a> Neighbourhood<'a> {
    pub fn radius(&self) -> f64 {
        self.filter.radius
    }

    /// The neighbours, by value, in canonical order (filtered as they are read).
    pub fn iter(&self) -> impl Iterator<Item = Neighbour> + 'a {
        let f = self.filter;
        self.entries.iter().filter_map(move |e| f.neighbour(e))
    }

    pub fn len(&self) -> usize {
        self.len
    }

    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// The nearest sensed neighbour behind i (clockwise side, d_ij > 0), if any (the first of
    /// equally near ones).
    pub fn left(&self) -> Option<Neighbour> {
        let e = self.entries.get(self.left?)?;
        self.filter.neighbour(e)
    }

    /// `start` + Σ_j term(d_ij, x_j) over the neighbours, lane-wise in canonical order: the
    /// pass of [`Sensor::sense`] again (for a neighbourhood built without the law's term).
    pub fn sum(&self, start: Lanes, term: impl Term) -> Lanes {
        run_pass(&self.filter, self.entries, start, &term).sum
    }
}

/// One sensing pass of an agent over the tick's sector entries, not yet run: what the law is
/// handed instead of the entries. The law runs it with its own term ([`SensePass::run`]) and
/// gets back the [`Neighbourhood`] and the sums; it cannot read the entries (the fields are
/// private to this module), so it never sees an entry beyond r_s, a refused one, or any
/// agent's world velocity: the term is called with (d_ij, x_j) of neighbours only.
pub struct SensePass<'s, 'a> {
    sensor: &'s mut Sensor,
    x_i: f64,
    entries: &'a [SectorEntry],
}

impl<'a> SensePass<'_, 'a> {
    /// x_i, the position the pass senses from.
    pub fn x(&self) -> f64 {
        self.x_i
    }

    /// r_s.
    pub fn radius(&self) -> f64 {
        self.sensor.radius
    }

    /// Runs the pass: [`Sensor::sense`] with `start` and `term`.
    pub fn run(self, start: Lanes, term: impl Term) -> (Neighbourhood<'a>, Lanes) {
        self.sensor.sense(self.x_i, self.entries, start, term)
    }
}

/// What the world reports about the agent itself: its world velocity (for the plant) and, for
/// a restarted agent, where its body is and its last mass coordinate.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OwnEntry {
    pub x: f64,
    pub mass: i64,
    /// w Σ_j f(d_ij) + d(x_i, t): nature's, for the plant.
    pub v_world: f64,
}

/// Why an entry was refused.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum BadEntry {
    /// x not finite or outside [−π, π).
    Position,
    /// Mass coordinate outside 0..=N.
    Mass,
    /// The own entry's world velocity is not finite.
    Velocity,
}

/// An agent's sensors: its id, N and the sensing radius r_s = Δ + mσ.
#[derive(Debug, Clone)]
pub struct Sensor {
    id: u32,
    radius: f64,
    n_agents: i64,
    rejected: u64,
}

impl Sensor {
    pub fn new(id: u32, radius: f64, n_agents: usize) -> Self {
        Self {
            id,
            radius,
            n_agents: n_agents as i64,
            rejected: 0,
        }
    }

    pub fn radius(&self) -> f64 {
        self.radius
    }

    /// Entries refused so far (each counted once, in the tick it was read).
    pub fn rejected(&self) -> u64 {
        self.rejected
    }

    fn check(&self, e: &SectorEntry) -> Result<(), BadEntry> {
        if !(e.x.is_finite() && (-PI..PI).contains(&e.x)) {
            return Err(BadEntry::Position);
        }
        if !(0..=self.n_agents).contains(&e.mass) {
            return Err(BadEntry::Mass);
        }
        Ok(())
    }

    /// The agent's own entry, if present and sound (a corrupted one is counted and treated as
    /// missing: the agent then holds its position).
    pub fn own(&mut self, entries: &[SectorEntry]) -> Option<OwnEntry> {
        let e = entries.iter().find(|e| e.id == self.id)?;
        self.own_entry(e)
    }

    /// [`Sensor::own`] among the entries `nbhd` was sensed from, found by the sensing pass
    /// itself (the first entry with the agent's id, as [`Sensor::own`] finds it), so the
    /// entries are read once.
    pub fn own_in(&mut self, nbhd: &Neighbourhood) -> Option<OwnEntry> {
        let e = nbhd.entries.get(nbhd.own?)?;
        self.own_entry(e)
    }

    fn own_entry(&mut self, e: &SectorEntry) -> Option<OwnEntry> {
        let ok = self.check(e).and_then(|()| {
            e.v_world
                .is_finite()
                .then_some(())
                .ok_or(BadEntry::Velocity)
        });
        match ok {
            Ok(()) => Some(OwnEntry {
                x: e.x,
                mass: e.mass,
                v_world: e.v_world,
            }),
            Err(why) => {
                self.rejected += 1;
                tracing::warn!(agent = self.id, "own sector entry refused ({why:?}): {e:?}");
                None
            }
        }
    }

    fn filter(&self, x_i: f64) -> Filter {
        Filter {
            x_i,
            radius: self.radius,
            me: self.id,
            top: self.n_agents.max(0) as u64,
            on_ring: (-PI..PI).contains(&x_i),
        }
    }

    /// The neighbours within r_s of `x_i` among `entries` (the own entry excluded, corrupted
    /// ones counted and dropped).
    pub fn neighbours<'a>(&mut self, x_i: f64, entries: &'a [SectorEntry]) -> Neighbourhood<'a> {
        self.sense(x_i, entries, [0.0; 4], |_, _| [0.0; 4]).0
    }

    /// [`Sensor::neighbours`], and in the same pass `start` + Σ_j term(d_ij, x_j) over them,
    /// lane-wise in canonical order.
    ///
    /// Per entry: the check (x ∈ [−π, π), which also refuses NaN and ±∞; n_j ∈ 0..=N), then
    /// d_ij = wrap(x_i − x_j), a neighbour iff |d_ij| ≤ r_s and j ≠ i; term(d_ij) is added iff
    /// j is one. The nearest neighbour behind i (smallest d_ij > 0, the first of equals) is
    /// tracked on the way, for the relay.
    pub fn sense<'a>(
        &mut self,
        x_i: f64,
        entries: &'a [SectorEntry],
        start: Lanes,
        term: impl Term,
    ) -> (Neighbourhood<'a>, Lanes) {
        let filter = self.filter(x_i);
        let p = run_pass(&filter, entries, start, &term);
        if p.refused > 0 {
            self.refuse(entries);
        }
        let nbhd = Neighbourhood {
            filter,
            entries,
            len: p.len,
            left: p.left,
            own: p.own,
        };
        (nbhd, p.sum)
    }

    /// The pass of an agent at `x_i` over `entries`, not yet run: what the law is handed
    /// ([`SensePass`]).
    pub fn pass<'s, 'a>(&'s mut self, x_i: f64, entries: &'a [SectorEntry]) -> SensePass<'s, 'a> {
        SensePass {
            sensor: self,
            x_i,
            entries,
        }
    }

    /// Counts (and logs) the refused entries of a pass that found some: rare, so off the loop.
    #[cold]
    fn refuse(&mut self, entries: &[SectorEntry]) {
        for e in entries.iter().filter(|e| e.id != self.id) {
            if let Err(why) = self.check(e) {
                self.rejected += 1;
                tracing::debug!(agent = self.id, "sector entry refused ({why:?}): {e:?}");
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use ringswarm_model::ring::wrap;

    fn entry(id: u32, x: f64, mass: i64) -> SectorEntry {
        SectorEntry {
            id,
            flags: 0,
            x,
            mass,
            v_world: 0.5,
        }
    }

    #[test]
    fn only_neighbours_within_the_radius_and_never_the_own_entry() {
        let mut s = Sensor::new(0, 0.5, 10);
        let es = [
            entry(0, 0.0, 0),
            entry(1, 0.3, 1),
            entry(2, -0.5, 2),
            entry(3, 0.51, 3),
            entry(4, 3.0, 4),
        ];
        let n = s.neighbours(0.0, &es);
        let ids: Vec<u32> = n.iter().map(|n| n.id).collect();
        assert_eq!(ids, vec![1, 2]);
        assert_eq!(n.len(), 2);
        assert!(n.iter().all(|nb| nb.d.abs() <= s.radius()));
        assert_eq!(s.own(&es).map(|o| o.v_world), Some(0.5));
        // across the wrap: x = 3.0 and x = −3.0 are 0.28 apart
        let n = s.neighbours(-3.0, &es);
        assert_eq!(n.iter().map(|n| n.id).collect::<Vec<_>>(), vec![4]);
        assert_eq!(s.rejected(), 0);
    }

    #[test]
    fn corrupted_entries_are_counted_and_never_sensed() {
        let mut s = Sensor::new(0, 3.2, 10);
        let es = [
            entry(1, f64::NAN, 1),
            entry(2, 4.0, 2),
            entry(3, -PI, 3),
            entry(4, 0.1, -1),
            entry(5, 0.1, 11),
            entry(6, f64::INFINITY, 6),
            entry(7, 0.2, 7),
        ];
        let n = s.neighbours(0.0, &es);
        // −π is on the ring; everything else but 7 is refused
        assert_eq!(n.iter().map(|n| n.id).collect::<Vec<_>>(), vec![3, 7]);
        assert_eq!(n.len(), 2);
        assert_eq!(s.rejected(), 5);
        let mut bad_own = entry(0, 0.0, 0);
        bad_own.v_world = f64::NAN;
        assert_eq!(s.own(&[bad_own]), None);
        assert_eq!(s.rejected(), 6);
        assert_eq!(s.own(&[]), None);
        assert_eq!(s.rejected(), 6);
        // a corrupted own entry is the plant's business (`own`), not counted again here
        let own_bad = [entry(0, f64::NAN, 0)];
        assert!(s.neighbours(0.0, &own_bad).is_empty());
        assert_eq!(s.rejected(), 6);
    }

    #[test]
    fn left_is_the_first_of_the_nearest_behind() {
        let mut s = Sensor::new(0, 1.0, 10);
        let few = [
            entry(1, -0.2, 1),
            entry(2, -0.1, 2),
            entry(3, -0.1, 3),
            entry(4, 0.3, 4),
        ];
        let n = s.neighbours(0.0, &few);
        assert_eq!(n.len(), 4);
        // d = x_i − x_j > 0 behind: ids 2 and 3 are equally near, the first one wins
        assert_eq!(n.left().map(|l| l.id), Some(2));
        assert_eq!(n.left().map(|l| l.d), Some(0.1));
        let ahead = s.neighbours(0.0, &few[3..]);
        assert_eq!(ahead.left(), None);
        assert_eq!(s.neighbours(0.0, &few), n);
    }

    /// The fused sum is the plain sequential sum over the neighbours, bit for bit, and a term
    /// that is NaN off the neighbourhood (an unsound entry, or one beyond r_s) adds nothing.
    #[test]
    fn the_fused_sum_is_the_sequential_sum_over_the_neighbours() {
        let es: Vec<SectorEntry> = (0..200u32)
            .map(|i| {
                let x = wrap(0.7 * i as f64 + 0.013 * (i as f64).powi(2));
                match i % 37 {
                    5 => entry(i, f64::NAN, 1),
                    9 => entry(i, x, -3),
                    _ => entry(i, x, i64::from(i % 10)),
                }
            })
            .collect();
        let term = |d: f64, x: f64| {
            let v = if d.abs() <= 0.9 { d.sin() } else { f64::NAN };
            [v, v * x, 1.0 / (1.0 + d * d), 0.25]
        };
        for x_i in [0.0, -3.1, 3.13, -PI, 7.0] {
            let mut s = Sensor::new(3, 0.9, 10);
            let (n, sum) = s.sense(x_i, &es, [1.5, 0.0, 0.0, 0.0], term);
            let mut want = [1.5, 0.0, 0.0, 0.0];
            for nb in n.iter() {
                assert_eq!(nb.d.to_bits(), wrap(x_i - nb.x).to_bits());
                for (w, t) in want.iter_mut().zip(term(nb.d, nb.x)) {
                    *w += t;
                }
            }
            assert_eq!(sum.map(f64::to_bits), want.map(f64::to_bits), "x_i = {x_i}");
            assert_eq!(n.len(), n.iter().count());
            assert_eq!(n.len() as f64 * 0.25, sum[3]);
            assert_eq!(n.sum([1.5, 0.0, 0.0, 0.0], term), sum);
            assert!(n.len() > 10, "{} neighbours", n.len());
        }
    }

    #[test]
    fn the_branch_free_wrap_is_wrap() {
        let mut z = -TAU;
        let near = [PI, -PI, 0.0, -0.0, TAU - 1e-15, -TAU + 1e-15];
        let probes = near
            .iter()
            .flat_map(|&c| [c, c.next_up(), c.next_down()])
            .filter(|z| z.abs() < TAU);
        for p in probes {
            assert_eq!(wrap_near(p).to_bits(), wrap(p).to_bits(), "z = {p:e}");
        }
        while z < TAU {
            if z.abs() < TAU {
                assert_eq!(wrap_near(z).to_bits(), wrap(z).to_bits(), "z = {z:e}");
            }
            z += 1.1e-4;
        }
    }
}

#[cfg(test)]
mod pass_tests {
    use super::*;
    use ringswarm_model::ring::wrap;

    /// A deterministic jumble: ring order with overtakes, duplicates, the own entry, entries
    /// on ±π, and corrupted ones (NaN, off-ring, impossible mass coordinates).
    fn jumble(n: usize) -> Vec<SectorEntry> {
        (0..n)
            .map(|i| {
                let u = i as f64;
                let x = wrap(-3.0 + 0.011 * u + 0.05 * (7.3 * u).sin());
                let (x, mass) = match i % 29 {
                    3 => (f64::NAN, 1),
                    7 => (x, -1),
                    11 => (x, 11),
                    13 => (4.0, 2),
                    17 => (-PI, 2),
                    19 => (f64::NEG_INFINITY, 2),
                    _ => (x, (i % 11) as i64),
                };
                let id = if i % 41 == 5 { 3 } else { i as u32 % 97 };
                SectorEntry {
                    id,
                    flags: i as u32,
                    x,
                    mass,
                    v_world: 0.0,
                }
            })
            .collect()
    }

    /// The AVX2 pass (where this CPU has it) gives the portable pass's bits: the sums, the
    /// count, the nearest neighbour behind and the refused entries, for lengths around the
    /// block and quad boundaries.
    #[test]
    fn the_simd_pass_is_the_portable_pass() {
        let es = jumble(700);
        let term = |d: f64, x: f64| [d.cos(), d * x, d.exp() - 1.0, 1.0];
        let mut checked = 0;
        for len in [0, 1, 3, 4, 5, 63, 64, 65, 67, 130, 257, 700] {
            for x_i in [-PI, -2.9, -1.0, 0.0, 0.37, 3.1] {
                for radius in [0.05, 0.6, 3.5] {
                    let s = Sensor::new(3, radius, 10);
                    let f = s.filter(x_i);
                    let a = pass_scalar::<true>(&f, &es[..len], [2.0, 0.0, 0.0, 0.0], &term);
                    assert_eq!(a.len as f64, a.sum[3]);
                    #[cfg(target_arch = "x86_64")]
                    if simd::available() {
                        let b = simd::pass(&f, &es[..len], [2.0, 0.0, 0.0, 0.0], &term);
                        let what = format!("len {len}, x_i {x_i}, r {radius}");
                        assert_eq!(a.sum.map(f64::to_bits), b.sum.map(f64::to_bits), "{what}");
                        assert_eq!(
                            (a.len, a.left, a.refused, a.own),
                            (b.len, b.left, b.refused, b.own),
                            "{what}"
                        );
                        checked += 1;
                    }
                }
            }
        }
        #[cfg(target_arch = "x86_64")]
        if simd::available() {
            assert_eq!(checked, 12 * 6 * 3);
        }
        // and the jumble does exercise every branch of the filter
        let mut s = Sensor::new(3, 3.5, 10);
        let n = s.neighbours(0.0, &es);
        assert!(s.rejected() > 100 && n.len() > 400 && n.left().is_some());
        // the pass finds the own entry where `own` finds it, at every length
        for len in [0, 3, 4, 5, 100, 101, 700] {
            let mut s = Sensor::new(3, 0.6, 10);
            let n = s.neighbours(0.2, &es[..len]);
            let found = es[..len].iter().position(|e| e.id == 3);
            assert_eq!(n.own, found, "len {len}");
            assert_eq!(s.own_in(&n), s.own(&es[..len]), "len {len}");
        }
    }
}
