//! One agent: own state (x_i, n_i, I_i), the last good mission, and the per-tick step.
//!
//! Each tick (ARCHITECTURE.md, "Timing"): read the world velocity from the own sector entry, sense neighbours
//! within r_s, update the mass coordinate, compute u_i, integrate x(k+1), publish.
use crate::control::{ControlOutput, LocalLaw};
use crate::mass;
use crate::perception::Perception;
use crate::plant;
use crate::sensing::Sensor;
use ringswarm_model::sectors::Sectors;
use ringswarm_proto::config::AgentConfig;
use ringswarm_proto::msg::{flags, AgentState, FieldError, MissionFields, SectorEntry, Tick};
use ringswarm_proto::scenario::MassCoordinate;
use ringswarm_transport::seam::AgentLink;
use std::sync::Arc;

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum StepError {
    #[error("agent {0}: no mission fields received yet")]
    NoFields(u32),
    #[error("agent {id}: own entry missing from the sector snapshots of tick {tick}")]
    NotInSnapshot { id: u32, tick: u64 },
}

/// Counters an agent reports.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct AgentStats {
    pub ticks: u64,
    /// Σ entries read from sector snapshots (own entry included).
    pub entries_read: u64,
    /// Σ neighbours within r_s.
    pub neighbours: u64,
    pub fields_rejected: u64,
    /// Mission-parameter blobs that failed to decode (the last good one is kept).
    pub params_rejected: u64,
    /// Sector entries refused by the sensors (non-finite or off-ring position, impossible
    /// mass coordinate, non-finite own world velocity).
    pub entries_rejected: u64,
    /// Ticks served with fields older than the version the tick names.
    pub fields_behind: u64,
}

#[derive(Debug, Clone)]
pub struct Agent {
    id: u32,
    x: f64,
    mass: i64,
    integral: f64,
    tick: u64,
    dt: f64,
    sensor: Sensor,
    perception: Perception,
    mode: MassCoordinate,
    law: LocalLaw,
    body: plant::Body,
    sectors: Sectors,
    fields: Option<Arc<MissionFields>>,
    wanted: Vec<usize>,
    entries: Vec<SectorEntry>,
    grid: usize,
    stats: AgentStats,
    last: Option<ControlOutput>,
    /// (Re)joining (ARCHITECTURE.md, "Faults and recovery"): publishes [`flags::JOINING`] until its first step.
    joining: bool,
    w: f64,
    /// How long the last `serve_tick`'s publish took (the tick breakdown's "publish").
    last_publish: std::time::Duration,
}

impl Agent {
    /// Agent `id` at x0 with launch rank `rank0` (its mass coordinate at start).
    pub fn new(config: &AgentConfig, id: u32, x0: f64, rank0: i64) -> Self {
        let radius = config.sensing_radius();
        Self {
            id,
            x: x0,
            mass: rank0,
            integral: 0.0,
            tick: 0,
            dt: config.dt,
            sensor: Sensor::new(id, radius, config.agents),
            perception: Perception::new(&config.perception, id),
            mode: config.law.mass_coordinate,
            law: LocalLaw::new(config),
            body: plant::Body::new(&config.plant, id, config.perception.seed, config.dt),
            sectors: Sectors::with_count(config.sectors),
            fields: None,
            wanted: Vec::new(),
            entries: Vec::new(),
            grid: config.grid,
            stats: AgentStats::default(),
            last: None,
            joining: false,
            w: config.w,
            last_publish: std::time::Duration::ZERO,
        }
    }

    /// A late joiner at `x0` (its body enters the ring there): it announces itself with
    /// [`flags::JOINING`] and guesses its mass coordinate from the mission, n_i ≈ P^d(x_i)/w − ½
    /// (the desired mass behind it), until the relay corrects it.
    pub fn joining_at(config: &AgentConfig, id: u32, x0: f64) -> Self {
        let mut a = Self::new(config, id, x0, 0);
        a.joining = true;
        a
    }

    /// A restarted agent: the process lost its state, its body is where it was. It reads its
    /// position and last mass coordinate from its own entry in the world's snapshot (what its
    /// sensors see), then the relay re-estimates the mass coordinate from its neighbours.
    pub fn restarted(config: &AgentConfig, id: u32) -> Self {
        let mut a = Self::new(config, id, f64::NAN, 0);
        a.joining = true;
        a
    }

    pub(crate) fn is_joining(&self) -> bool {
        self.joining
    }

    /// Counts a mission-parameter blob that failed to decode.
    pub fn reject_params(&mut self) {
        self.stats.params_rejected += 1;
    }

    pub fn mass(&self) -> i64 {
        self.mass
    }

    /// I_i, the integral of E(x_i) along the agent's path (bounded by [`Gains::integrate`]).
    ///
    /// [`Gains::integrate`]: crate::control::Gains::integrate
    pub fn integral(&self) -> f64 {
        self.integral
    }

    pub fn id(&self) -> u32 {
        self.id
    }
    pub fn x(&self) -> f64 {
        self.x
    }
    /// Whether its law reads the run's shared kernel tables.
    pub fn tables_mapped(&self) -> bool {
        self.law.tables_mapped()
    }
    pub fn stats(&self) -> AgentStats {
        AgentStats {
            entries_rejected: self.sensor.rejected(),
            ..self.stats
        }
    }
    pub fn last_output(&self) -> Option<ControlOutput> {
        self.last
    }
    /// What its body was commanded so far (steps, saturated steps, the largest |u_i|).
    pub fn actuation(&self) -> plant::Actuation {
        self.body.actuation()
    }
    /// Its last step's motion (world velocity, command before and after saturation).
    pub fn last_motion(&self) -> plant::Motion {
        self.body.last_motion()
    }
    /// How long the last [`Agent::serve_tick`] spent publishing its state.
    pub(crate) fn last_publish(&self) -> std::time::Duration {
        self.last_publish
    }

    pub fn fields_version(&self) -> Option<u64> {
        self.fields.as_ref().map(|f| f.version)
    }

    /// The state to publish.
    pub fn state(&self) -> AgentState {
        AgentState {
            id: self.id,
            flags: if self.joining { flags::JOINING } else { 0 },
            tick: self.tick,
            x: self.x,
            mass: self.mass,
        }
    }

    /// The sectors the sensing arc touches now (re-evaluated every tick as the agent moves);
    /// every sector while a restarted agent looks for its own entry.
    pub fn wanted_sectors(&self, out: &mut Vec<usize>) {
        if self.x.is_finite() {
            self.sectors.touched(self.x, self.sensor.radius(), out);
        } else {
            out.clear();
            out.extend(0..self.sectors.count());
        }
    }

    /// Applies a mission sample after validation; a bad one is counted and dropped, the last
    /// good one stays.
    pub fn apply_fields(&mut self, f: Arc<MissionFields>) -> Result<(), FieldError> {
        match f.validate(self.grid, self.fields_version()) {
            Ok(()) => {
                self.fields = Some(f);
                Ok(())
            }
            Err(e) => {
                self.stats.fields_rejected += 1;
                Err(e)
            }
        }
    }

    /// One lock-step tick: `entries` are the snapshots of the wanted sectors for `tick`
    /// (borrowed: sensing stores nothing per entry, so the in-process engine's agents share one
    /// snapshot and no per-agent or per-thread neighbour buffer exists).
    pub fn step(&mut self, tick: &Tick, entries: &[SectorEntry]) -> Result<AgentState, StepError> {
        let fields = self.fields.as_ref().ok_or(StepError::NoFields(self.id))?;
        if tick.fields_version != fields.version && tick.fields_version != 0 {
            // the tick says which fields it is for; ours are older (or a forgery was refused)
            self.stats.fields_behind += 1;
        }
        let read = entries.len() as u64;
        let entries = self.perception.perceive(tick.tick, entries);
        let missing = StepError::NotInSnapshot {
            id: self.id,
            tick: tick.tick,
        };
        let restarted = self.joining && !self.x.is_finite();
        if restarted {
            // the world's record of the body and of its last estimate
            let own = self.sensor.own(entries).ok_or(missing.clone())?;
            self.x = own.x;
            self.mass = own.mass;
        }
        // one pass: the neighbours, the law's sensed sums, the relay's left neighbour and the
        // own entry (nature's world velocity, for the plant)
        // the relay's count of the neighbours between the cut and i is taken in that pass too
        let plan = mass::plan(self.x, fields.x_c, self.sensor.radius());
        let between = match self.mode {
            MassCoordinate::Relay => plan.between(),
            MassCoordinate::Oracle => None,
        };
        let pass = self.sensor.pass(self.x, entries);
        let (nbhd, sums, counted) = self.law.sense_counting(pass, fields.x_c, between);
        let own = self.sensor.own_in(&nbhd).ok_or(missing)?;
        let v_world = own.v_world;
        if self.joining && !restarted {
            let grid = ringswarm_model::grid::Grid::new(fields.pd.len());
            self.mass = (grid.interp(&fields.pd, self.x) / self.w - 0.5).round() as i64;
        }
        self.mass = match self.mode {
            MassCoordinate::Relay => {
                mass::relay_counted(self.mass, tick.n_live, plan, &nbhd, counted)
            }
            MassCoordinate::Oracle => own.mass,
        };
        let out = self
            .law
            .compute_with(self.x, sums, fields, self.mass, self.integral);
        self.integral = self.law.gains().integrate(self.integral, out.e, self.dt);
        self.x = self.body.step(self.x, v_world, out.u, self.dt, tick.tick);
        self.tick = tick.tick.saturating_add(1);
        self.stats.ticks += 1;
        self.stats.entries_read += read;
        self.stats.neighbours += nbhd.len() as u64;
        self.last = Some(out);
        self.joining = false;
        Ok(self.state())
    }
}

/// Why serving a tick failed.
#[derive(Debug, thiserror::Error)]
pub enum ServeError<E: std::error::Error + 'static> {
    #[error("transport: {0}")]
    Link(#[source] E),
    #[error(transparent)]
    Step(#[from] StepError),
}

impl Agent {
    /// Serves one tick over any transport: newest fields (validated), the wanted sectors,
    /// [`Agent::step`], publish. The same code runs in-process and in an agent process.
    pub fn serve_tick<L: AgentLink>(
        &mut self,
        link: &mut L,
        tick: &Tick,
    ) -> Result<AgentState, ServeError<L::Error>> {
        if let Some(f) = link
            .read_fields(self.fields_version())
            .map_err(ServeError::Link)?
        {
            if let Err(e) = self.apply_fields(f) {
                tracing::warn!(agent = self.id, "rejected mission fields: {e}");
            }
        }
        let mut wanted = std::mem::take(&mut self.wanted);
        let mut entries = std::mem::take(&mut self.entries);
        self.wanted_sectors(&mut wanted);
        // lent by the transport where it can (iceoryx2, one sector: the sample itself)
        let result = match link.sector_view(&wanted, &mut entries) {
            Ok(view) => self.step(tick, view).map_err(ServeError::from),
            Err(e) => Err(ServeError::Link(e)),
        };
        self.wanted = wanted;
        self.entries = entries;
        let state = result?;
        let t0 = std::time::Instant::now();
        link.publish_state(&state).map_err(ServeError::Link)?;
        self.last_publish = t0.elapsed();
        Ok(state)
    }
}
