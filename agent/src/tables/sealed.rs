//! A run's kernel tables in one sealed memory file: the launcher builds them once
//! ([`KernelTables::seal`]) and every agent process it starts maps the same pages read-only
//! ([`KernelTables::adopt`]) instead of building a private copy.
//!
//! Why: the tables are a pure function of the mission's public parameters (g, l, Δ, κ), the
//! same in every agent, and 256 KB of cells each. With a private copy per process, 100 agents
//! taking turns on 2 cores read 25 MB of tables, so every tick's cell reads missed the caches
//! the previous agent had warmed; with one physical copy they hit them. It also spares each
//! agent the ≈ 1.2 ms of building them at start-up.
//!
//! The file is a memfd: it has no name in any file system and is freed with the last process
//! that holds it, so a SIGKILL of anyone leaves nothing behind. It is sealed against writing,
//! shrinking and growing before any agent is started, so the agents' shared references can
//! never change under them. Layout (native endianness: the file never leaves the host):
//! one header page (`Header`), then the M cells (64 B each, page-aligned), then the CDF
//! nodes of the kernel ([`VonMises::cdf_nodes`]). An agent refuses a file that is not sealed,
//! not of this layout, or whose checksum does not match, and then builds its own tables.
use super::{cache, Cell, Cells, KernelTables, Key, TABLE_CELLS};
use bytemuck::{Pod, Zeroable};
use ringswarm_model::kde::VonMises;
use rustix::fs::{MemfdFlags, SealFlags};
use std::fs::File;
use std::io::Write;
use std::os::fd::{AsRawFd, RawFd};
use std::sync::Arc;

const MAGIC: [u8; 8] = *b"RSWTABLE";
/// The layout of this file; a different one is refused.
const VERSION: u64 = 1;
/// The header's page: the cells start page-aligned (hence 64-byte aligned) in the mapping.
const HEADER: usize = 4096;
const CELL_BYTES: usize = TABLE_CELLS * std::mem::size_of::<Cell>();
/// The seals an agent requires: no write, no shrink, no grow, and no seal removed.
const SEALS: SealFlags = SealFlags::WRITE
    .union(SealFlags::SHRINK)
    .union(SealFlags::GROW)
    .union(SealFlags::SEAL);

/// The first bytes of the file.
#[derive(Debug, Clone, Copy, PartialEq, Pod, Zeroable)]
#[repr(C)]
struct Header {
    magic: [u8; 8],
    version: u64,
    /// M, and the bytes of one cell: a build with another table is refused.
    cells: u64,
    cell_bytes: u64,
    /// How many CDF nodes follow the cells.
    cdf_nodes: u64,
    /// (g, l, Δ, κ) as bits: the tables are installed under these parameters only.
    key: Key,
    /// [`checksum`] of the cells and the nodes.
    checksum: u64,
}

/// FNV-1a over 64-bit words: a file cut short or written by a different build is caught
/// (the seals, not this, keep it from changing afterwards).
fn checksum(bytes: &[u8]) -> u64 {
    bytes
        .chunks(8)
        .fold(0xcbf2_9ce4_8422_2325, |h: u64, w: &[u8]| {
            let mut word = [0u8; 8];
            word[..w.len()].copy_from_slice(w);
            (h ^ u64::from_ne_bytes(word)).wrapping_mul(0x0000_0100_0000_01b3)
        })
}

/// The header's checksum: of the cells, and of the CDF nodes.
fn checksum_of(cells: &[u8], nodes: &[u8]) -> u64 {
    checksum(cells) ^ checksum(nodes).rotate_left(1)
}

/// Why the launcher could not share its tables (the agents then build their own).
#[derive(Debug, thiserror::Error)]
pub enum SealError {
    #[error("creating the tables' memory file: {0}")]
    Create(#[source] std::io::Error),
    #[error("writing the tables' memory file: {0}")]
    Write(#[source] std::io::Error),
    #[error("sealing the tables' memory file: {0}")]
    Seal(#[source] std::io::Error),
}

/// Why an agent did not adopt the tables it was handed (it then builds its own).
#[derive(Debug, thiserror::Error)]
pub enum AdoptError {
    #[error("descriptor {fd}: cannot reopen it read-only: {source}")]
    Reopen {
        fd: RawFd,
        #[source]
        source: std::io::Error,
    },
    #[error("not a sealed memory file (seals {0:?}, required {SEALS:?})")]
    NotSealed(Option<SealFlags>),
    #[error("cannot map it: {0}")]
    Map(#[source] std::io::Error),
    #[error("{0} bytes: shorter than its header says")]
    Short(usize),
    #[error("not a ringswarm tables file of this build (header {0:?})")]
    Layout(Box<[u8]>),
    #[error("checksum mismatch (stored {stored:#x}, computed {computed:#x})")]
    Checksum { stored: u64, computed: u64 },
    #[error("its CDF nodes are not a kernel's (count, ends or order)")]
    Nodes,
}

/// The run's tables in a sealed memory file, held by the launcher for the whole run: its
/// descriptor is inherited by every process the launcher starts (`--tables-fd`).
#[derive(Debug)]
pub struct SealedTables {
    file: File,
    bytes: usize,
}

impl SealedTables {
    /// The descriptor number the children inherit.
    pub fn fd(&self) -> RawFd {
        self.file.as_raw_fd()
    }

    /// The file's size in bytes.
    pub fn bytes(&self) -> usize {
        self.bytes
    }
}

/// A run's cells, mapped read-only: checked once when adopted ([`KernelTables::adopt_file`]).
#[derive(Debug)]
pub(super) struct Mapped {
    map: memmap2::Mmap,
}

impl Mapped {
    /// The cells: the mapping is at least `HEADER + CELL_BYTES` long and page-aligned (checked
    /// at adoption), so this cast cannot fail.
    #[inline(always)]
    pub(super) fn cells(&self) -> &[Cell; TABLE_CELLS] {
        bytemuck::from_bytes(&self.map[HEADER..HEADER + CELL_BYTES])
    }
}

impl KernelTables {
    /// Writes these tables into a new memory file and seals it (the launcher's side). The
    /// descriptor is *not* close-on-exec: every child the launcher starts inherits it.
    pub fn seal(&self) -> Result<SealedTables, SealError> {
        let cells: &[u8] = bytemuck::cast_slice(self.cells().as_slice());
        let nodes: &[u8] = bytemuck::cast_slice(self.kernel.cdf_nodes());
        let header = Header {
            magic: MAGIC,
            version: VERSION,
            cells: TABLE_CELLS as u64,
            cell_bytes: std::mem::size_of::<Cell>() as u64,
            cdf_nodes: self.kernel.cdf_nodes().len() as u64,
            key: self.key,
            checksum: checksum_of(cells, nodes),
        };
        let mut page = vec![0u8; HEADER];
        page[..std::mem::size_of::<Header>()].copy_from_slice(bytemuck::bytes_of(&header));
        let fd = rustix::fs::memfd_create("ringswarm-tables", MemfdFlags::ALLOW_SEALING)
            .map_err(|e| SealError::Create(e.into()))?;
        let mut file = File::from(fd);
        for part in [&page[..], cells, nodes] {
            file.write_all(part).map_err(SealError::Write)?;
        }
        rustix::fs::fcntl_add_seals(&file, SEALS).map_err(|e| SealError::Seal(e.into()))?;
        Ok(SealedTables {
            file,
            bytes: HEADER + cells.len() + nodes.len(),
        })
    }

    /// The agent's side: reopens the inherited descriptor `fd` read-only, checks and maps it
    /// ([`KernelTables::adopt_file`]), then closes the inherited one. Call it before the
    /// process opens anything else, so that `fd` can only be what the launcher passed.
    pub fn adopt(fd: RawFd) -> Result<Arc<KernelTables>, AdoptError> {
        let file = File::open(format!("/proc/self/fd/{fd}"))
            .map_err(|source| AdoptError::Reopen { fd, source })?;
        let tables = Self::adopt_file(file)?;
        // it was the launcher's tables file (checked): the read-only reopening replaces it
        let _ = nix::unistd::close(fd);
        Ok(tables)
    }

    /// Maps a sealed tables file and puts its tables into this process's cache under the
    /// parameters it names, so that [`KernelTables::shared`] returns them for those; other
    /// parameters still get tables built here.
    pub fn adopt_file(file: File) -> Result<Arc<KernelTables>, AdoptError> {
        let seals = rustix::fs::fcntl_get_seals(&file).ok();
        if !seals.is_some_and(|s| s.contains(SEALS)) {
            return Err(AdoptError::NotSealed(seals));
        }
        // SAFETY: the file is sealed against writing, shrinking and growing, and the seals
        // cannot be removed (checked just above), so its bytes and size cannot change for as
        // long as the mapping lives: the shared references the mapping hands out stay valid.
        #[allow(unsafe_code)]
        let map = unsafe { memmap2::Mmap::map(&file) }.map_err(AdoptError::Map)?;
        let Some(head) = map.get(..std::mem::size_of::<Header>()) else {
            return Err(AdoptError::Short(map.len()));
        };
        let header: Header = bytemuck::pod_read_unaligned(head);
        let expected = (
            MAGIC,
            VERSION,
            TABLE_CELLS as u64,
            std::mem::size_of::<Cell>() as u64,
        );
        if (
            header.magic,
            header.version,
            header.cells,
            header.cell_bytes,
        ) != expected
        {
            return Err(AdoptError::Layout(head.into()));
        }
        let nodes_at = HEADER + CELL_BYTES;
        let nodes_len = usize::try_from(header.cdf_nodes)
            .ok()
            .and_then(|n| n.checked_mul(8))
            .ok_or(AdoptError::Short(map.len()))?;
        let (Some(cells), Some(nodes)) = (
            map.get(HEADER..nodes_at),
            map.get(nodes_at..nodes_at.saturating_add(nodes_len)),
        ) else {
            return Err(AdoptError::Short(map.len()));
        };
        // the cast `Mapped::cells` makes on every call, checked once here
        if bytemuck::try_from_bytes::<[Cell; TABLE_CELLS]>(cells).is_err() {
            return Err(AdoptError::Layout(head.into()));
        }
        let computed = checksum_of(cells, nodes);
        if computed != header.checksum {
            return Err(AdoptError::Checksum {
                stored: header.checksum,
                computed,
            });
        }
        let nodes: Vec<f64> = nodes
            .chunks_exact(8)
            .map(bytemuck::pod_read_unaligned)
            .collect();
        let kappa = f64::from_bits(header.key[3]);
        let kernel = VonMises::with_cdf_nodes(kappa, nodes).ok_or(AdoptError::Nodes)?;
        let tables = Arc::new(KernelTables::assemble(
            Cells::Mapped(Mapped { map }),
            kernel,
            header.key,
        ));
        cache().insert(header.key, tables.clone());
        Ok(tables)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use ringswarm_model::kernel::Morse;
    use std::f64::consts::PI;
    use std::io::{Seek, SeekFrom};

    fn built() -> KernelTables {
        // parameters no other test of this process uses (the cache is per process)
        KernelTables::new(Morse::new(0.5, 0.5), 0.3 * PI, 87.0)
    }

    #[test]
    fn the_adopted_tables_are_the_built_ones_bit_for_bit() {
        let t = built();
        let sealed = t.seal().expect("seal");
        let file = File::open(format!("/proc/self/fd/{}", sealed.fd())).expect("reopen");
        let a = KernelTables::adopt_file(file).expect("adopt");
        assert!(a.is_mapped() && !t.is_mapped());
        assert_eq!(t.cells(), a.cells());
        assert_eq!(t.kernel.cdf_nodes(), a.kernel.cdf_nodes());
        assert_eq!(
            (t.support, t.inv_h, t.key, t.k0()),
            (a.support, a.inv_h, a.key, a.k0())
        );
        for k in 0..1000 {
            let z = -PI + k as f64 * 0.00628;
            assert_eq!(t.lanes(z).map(f64::to_bits), a.lanes(z).map(f64::to_bits));
            assert_eq!(t.cut_spill(z + PI).to_bits(), a.cut_spill(z + PI).to_bits());
        }
        // and `shared` now hands out the mapped copy for these parameters
        let s = KernelTables::shared(Morse::new(0.5, 0.5), 0.3 * PI, 87.0);
        assert!(s.is_mapped());
    }

    #[test]
    fn the_sealed_file_cannot_be_written() {
        let sealed = built().seal().expect("seal");
        let mut f = std::fs::OpenOptions::new()
            .write(true)
            .open(format!("/proc/self/fd/{}", sealed.fd()))
            .expect("open for writing");
        f.seek(SeekFrom::Start(HEADER as u64)).expect("seek");
        assert!(
            f.write_all(&[1, 2, 3]).is_err(),
            "a sealed file took a write"
        );
        assert!(f.set_len(10).is_err(), "a sealed file was shrunk");
    }

    /// A file with these bytes, sealed or not.
    fn file_of(bytes: &[u8], seal: bool) -> File {
        let fd = rustix::fs::memfd_create("t", MemfdFlags::ALLOW_SEALING).expect("memfd");
        let mut f = File::from(fd);
        f.write_all(bytes).expect("write");
        if seal {
            rustix::fs::fcntl_add_seals(&f, SEALS).expect("seal");
        }
        f
    }

    fn bytes_of(sealed: &SealedTables) -> Vec<u8> {
        std::fs::read(format!("/proc/self/fd/{}", sealed.fd())).expect("read")
    }

    #[test]
    fn a_bad_file_is_refused() {
        let good = bytes_of(&built().seal().expect("seal"));
        assert_eq!(good.len(), HEADER + CELL_BYTES + 8 * 4097);
        let adopt = |b: &[u8], seal| KernelTables::adopt_file(file_of(b, seal));
        assert!(adopt(&good, true).is_ok());
        assert!(matches!(adopt(&good, false), Err(AdoptError::NotSealed(_))));
        let mut flipped = good.clone();
        flipped[HEADER + 1000] ^= 1;
        assert!(matches!(
            adopt(&flipped, true),
            Err(AdoptError::Checksum { .. })
        ));
        let mut other = good.clone();
        other[8] = 2; // version
        assert!(matches!(adopt(&other, true), Err(AdoptError::Layout(_))));
        assert!(matches!(
            adopt(&good[..HEADER + 100], true),
            Err(AdoptError::Short(_))
        ));
        assert!(matches!(
            adopt(&good[..20], true),
            Err(AdoptError::Short(_))
        ));
        assert!(matches!(
            adopt(&[], true),
            Err(AdoptError::Map(_) | AdoptError::Short(_))
        ));
    }
}
