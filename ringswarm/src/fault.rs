//! `--fault ACTION:TARGET@T[..T2]` (ARCHITECTURE.md, "Faults and recovery"; docs/guide/faults.md): the grammar, and the planner that turns a
//! run's fault specs into the timed signals the launcher sends. Pure: no processes, no IPC, so
//! every rule (ranges, conflicts, "one agent stays up") is checked before anything is spawned.
//!
//! Each fault holds its agents (or the coordinator) down over a closed window `[T, T2]`
//! (`[T, ∞)` without `..T2`; `[T, T]` for a plain restart). Closed, because at equal times the
//! launcher sends kills and stops before spawns and conts, so an agent coming back at `t` is
//! still down while another goes down at `t`.
use rand_chacha::rand_core::{RngCore, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::fmt;
use std::str::FromStr;

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Action {
    Kill,
    Stop,
    Restart,
}

impl Action {
    /// The step that takes `who` down (an agent, or the coordinator for `None`) and the one
    /// that brings it back.
    fn steps(self, who: Option<u32>) -> (Step, Step) {
        use Step::*;
        match (self, who) {
            (Action::Stop, Some(i)) => (StopAgent(i), ContAgent(i)),
            (_, Some(i)) => (KillAgent(i), SpawnAgent(i)),
            (Action::Stop, None) => (StopCoordinator, ContCoordinator),
            (_, None) => (KillCoordinator, SpawnCoordinator),
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Target {
    Agent(u32),
    /// COUNT distinct agents, chosen from `runtime.seed`.
    Agents(usize),
    Coordinator,
}

/// One `--fault` argument, parsed but not yet checked against a scenario (see [`plan`]).
#[derive(Debug, Clone, PartialEq)]
pub struct FaultSpec {
    /// The argument as given (trimmed): error messages and `summary.json` quote it.
    pub text: String,
    pub action: Action,
    pub target: Target,
    pub at: f64,
    pub until: Option<f64>,
}

/// Every message quotes the spec and names the offending part, so a bad CLI line is fixed at once.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum FaultError {
    #[error("--fault \"{spec}\": missing '{sep}' (expected ACTION:TARGET@T[..T2])")]
    Syntax { spec: String, sep: &'static str },
    #[error("--fault \"{spec}\": unknown action \"{action}\" (allowed: kill, stop, restart)")]
    UnknownAction { spec: String, action: String },
    #[error(
        "--fault \"{spec}\": unknown target \"{target}\" \
         (allowed: agent=ID, agents=COUNT, coordinator)"
    )]
    UnknownTarget { spec: String, target: String },
    #[error("--fault \"{spec}\": malformed {field} \"{value}\" (expected {expected})")]
    Malformed {
        spec: String,
        field: &'static str,
        value: String,
        expected: &'static str,
    },
    #[error("--fault \"{spec}\": {field} {value} out of range {range}")]
    OutOfRange {
        spec: String,
        field: &'static str,
        value: String,
        range: String,
    },
    #[error(
        "--fault \"{spec}\": stop of the coordinator needs an end time T2 \
         (stop:coordinator@T..T2), else the run could never finish"
    )]
    CoordinatorStopForever { spec: String },
    #[error(
        "--fault \"{spec}\": agent {id} is already down or stopped during {window} \
         by --fault \"{other}\" (one fault per agent at a time)"
    )]
    AgentConflict {
        spec: String,
        other: String,
        id: u32,
        window: String,
    },
    #[error(
        "--fault \"{spec}\": overlaps --fault \"{other}\" during {window} \
         (coordinator faults must not overlap)"
    )]
    CoordinatorOverlap {
        spec: String,
        other: String,
        window: String,
    },
    #[error(
        "--fault \"{spec}\": no agent would be up at t = {t} \
         (at least one of swarm.agents = {n} must stay live)"
    )]
    NoLiveAgent { spec: String, t: f64, n: usize },
}

impl FaultError {
    fn out_of_range(
        s: &FaultSpec,
        field: &'static str,
        v: impl fmt::Display,
        range: String,
    ) -> Self {
        let (spec, value) = (s.text.clone(), v.to_string());
        FaultError::OutOfRange {
            spec,
            field,
            value,
            range,
        }
    }
}

/// One signal the launcher sends, at scenario time `t`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Step {
    KillAgent(u32),
    StopAgent(u32),
    ContAgent(u32),
    SpawnAgent(u32),
    KillCoordinator,
    StopCoordinator,
    ContCoordinator,
    SpawnCoordinator,
}

impl Step {
    /// The agent this step signals (`None` for the coordinator).
    pub fn agent(&self) -> Option<u32> {
        match *self {
            Step::KillAgent(i) | Step::StopAgent(i) | Step::ContAgent(i) | Step::SpawnAgent(i) => {
                Some(i)
            }
            _ => None,
        }
    }
    /// Kills and stops come before spawns and conts at equal times (see the module doc).
    pub(crate) fn takes_down(&self) -> bool {
        matches!(
            self,
            Step::KillAgent(_) | Step::StopAgent(_) | Step::KillCoordinator | Step::StopCoordinator
        )
    }
}

impl fmt::Display for Step {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let what = match self {
            Step::KillAgent(_) | Step::KillCoordinator => "SIGKILL",
            Step::StopAgent(_) | Step::StopCoordinator => "SIGSTOP",
            Step::ContAgent(_) | Step::ContCoordinator => "SIGCONT",
            Step::SpawnAgent(_) | Step::SpawnCoordinator => "respawn",
        };
        match self.agent() {
            Some(i) => write!(f, "{what} agent {i}"),
            None => write!(f, "{what} coordinator"),
        }
    }
}

/// Copy: three small fields, so the launcher can index its plan by value.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Planned {
    pub t: f64,
    pub step: Step,
    /// index into the specs slice
    pub fault: usize,
}

impl FromStr for FaultSpec {
    type Err = FaultError;
    /// Grammar only: ranges and conflicts need the scenario and are [`plan`]'s job.
    fn from_str(s: &str) -> Result<Self, FaultError> {
        let text = s.trim().to_string();
        let spec = || text.clone();
        let syntax = |sep| FaultError::Syntax { spec: spec(), sep };
        let (head, times) = text.split_once('@').ok_or_else(|| syntax("@"))?;
        let (action, target) = head.split_once(':').ok_or_else(|| syntax(":"))?;
        let action = match action {
            "kill" => Action::Kill,
            "stop" => Action::Stop,
            "restart" => Action::Restart,
            other => {
                let (spec, action) = (spec(), other.to_string());
                return Err(FaultError::UnknownAction { spec, action });
            }
        };
        let malformed = |field, value: &str, expected| FaultError::Malformed {
            spec: spec(),
            field,
            value: value.into(),
            expected,
        };
        const INT: &str = "a non-negative integer";
        let target = match target.split_once('=') {
            None if target == "coordinator" => Target::Coordinator,
            Some(("agent", v)) => {
                Target::Agent(v.parse().map_err(|_| malformed("agent id", v, INT))?)
            }
            Some(("agents", v)) => {
                Target::Agents(v.parse().map_err(|_| malformed("agent count", v, INT))?)
            }
            _ => {
                let (spec, target) = (spec(), target.to_string());
                return Err(FaultError::UnknownTarget { spec, target });
            }
        };
        const NUM: &str = "a number such as 2, 2.0 or 1e-1";
        let time = |field, v: &str| v.parse::<f64>().map_err(|_| malformed(field, v, NUM));
        let (at, until) = match times.split_once("..") {
            Some((a, b)) => (time("start time T", a)?, Some(time("end time T2", b)?)),
            None => (time("start time T", times)?, None),
        };
        Ok(FaultSpec {
            text,
            action,
            target,
            at,
            until,
        })
    }
}

/// A closed down-window `[lo, hi]` held by spec `fault`.
#[derive(Clone, Copy)]
struct Window {
    lo: f64,
    hi: f64,
    fault: usize,
}

impl Window {
    fn overlaps(&self, o: &Window) -> bool {
        self.lo <= o.hi && o.lo <= self.hi
    }
}

impl fmt::Display for Window {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self.hi.is_finite() {
            true => write!(f, "[{}, {}]", self.lo, self.hi),
            false => write!(f, "[{}, end of run)", self.lo),
        }
    }
}

/// Uniform in `0..n` (n > 0) from raw `next_u64` (Lemire's method), so the choice depends only
/// on ChaCha8's stream and not on a `rand` version's sampling algorithms.
fn below(rng: &mut ChaCha8Rng, n: u64) -> u64 {
    let threshold = n.wrapping_neg() % n;
    loop {
        let m = u128::from(rng.next_u64()) * u128::from(n);
        if m as u64 >= threshold {
            return (m >> 64) as u64;
        }
    }
}

/// Validates the specs against the scenario (N agents, t_final) and expands them into steps sorted by (t, order of kill/stop before spawn/cont at equal t, then spec index).
///
/// Explicit `agent=ID` and `coordinator` specs are placed first (in spec order), then each
/// `agents=K` in spec order picks K agents that are up over its whole window, so a random
/// choice never collides with an explicit one.
pub fn plan(
    specs: &[FaultSpec],
    n_agents: usize,
    t_final: f64,
    seed: u64,
) -> Result<Vec<Planned>, FaultError> {
    let mut windows = Vec::with_capacity(specs.len());
    for (fault, s) in specs.iter().enumerate() {
        let range = |field, v: f64, r| FaultError::out_of_range(s, field, v, r);
        if !(s.at.is_finite() && (0.0..t_final).contains(&s.at)) {
            let r = format!("[0, {t_final}) (plant.t_final = {t_final})");
            return Err(range("start time T", s.at, r));
        }
        if let Some(u) = s.until.filter(|&u| !(u > s.at && u <= t_final)) {
            let r = format!(
                "({}, {t_final}] (after T, at most plant.t_final = {t_final})",
                s.at
            );
            return Err(range("end time T2", u, r));
        }
        match s.target {
            Target::Agent(id) if id as usize >= n_agents => {
                let r = format!("0..{n_agents} (swarm.agents = {n_agents})");
                return Err(range("agent id", f64::from(id), r));
            }
            Target::Agents(0) => return Err(range("agent count", 0.0, format!("1..={n_agents}"))),
            Target::Coordinator if s.action == Action::Stop && s.until.is_none() => {
                return Err(FaultError::CoordinatorStopForever {
                    spec: s.text.clone(),
                })
            }
            _ => {}
        }
        let (lo, hi) = match (s.until, s.action) {
            (Some(u), _) => (s.at, u),
            (None, Action::Restart) => (s.at, s.at),
            (None, _) => (s.at, f64::INFINITY),
        };
        windows.push(Window { lo, hi, fault });
    }
    let mut agents: Vec<Vec<Window>> = vec![Vec::new(); n_agents];
    let mut coordinator: Vec<Window> = Vec::new();
    let mut out = Vec::new();
    let is_random = |w: &&Window| matches!(specs[w.fault].target, Target::Agents(_));
    let order = windows
        .iter()
        .filter(|w| !is_random(w))
        .chain(windows.iter().filter(is_random));
    for &w in order {
        let (s, fault) = (&specs[w.fault], w.fault);
        let (spec, other) = (s.text.clone(), |o: &Window| specs[o.fault].text.clone());
        let who: Vec<Option<u32>> = match s.target {
            Target::Coordinator => {
                if let Some(o) = coordinator.iter().find(|o| o.overlaps(&w)) {
                    let (other, window) = (other(o), w.to_string());
                    return Err(FaultError::CoordinatorOverlap {
                        spec,
                        other,
                        window,
                    });
                }
                coordinator.push(w);
                vec![None]
            }
            Target::Agent(id) => {
                if let Some(o) = agents[id as usize].iter().find(|o| o.overlaps(&w)) {
                    let (other, window) = (other(o), o.to_string());
                    return Err(FaultError::AgentConflict {
                        spec,
                        other,
                        id,
                        window,
                    });
                }
                vec![Some(id)]
            }
            Target::Agents(k) => {
                let mut up: Vec<u32> = (0..n_agents)
                    .filter(|&i| agents[i].iter().all(|o| !o.overlaps(&w)))
                    .filter_map(|i| u32::try_from(i).ok())
                    .collect();
                if k > up.len() {
                    let r = format!("1..={} (agents up during {w})", up.len());
                    return Err(FaultError::out_of_range(s, "agent count", k, r));
                }
                // The spec index, spread over all 64 bits, gives each agents=K its own draw.
                let mix = (fault as u64 + 1).wrapping_mul(0x9E37_79B9_7F4A_7C15);
                let mut rng = ChaCha8Rng::seed_from_u64(seed ^ mix);
                for i in 0..k {
                    let j = i + below(&mut rng, (up.len() - i) as u64) as usize;
                    up.swap(i, j);
                }
                up.truncate(k);
                up.sort_unstable();
                up.into_iter().map(Some).collect()
            }
        };
        // A restart always comes back (at T2, else at T); kill and stop only with `..T2`.
        let back = (s.action == Action::Restart).then_some(w.hi).or(s.until);
        for who in who {
            let (down, up) = s.action.steps(who);
            if let Some(id) = who {
                agents[id as usize].push(w);
            }
            let mut push = |t, step| out.push(Planned { t, step, fault });
            push(w.lo, down);
            back.into_iter().for_each(|t| push(t, up));
        }
    }
    // At least one agent up at every moment: sweep the windows' edges, a start before an end
    // at equal t, as the windows are closed.
    let mut edges: Vec<(f64, i32, usize)> = agents
        .iter()
        .flatten()
        .flat_map(|w| [(w.lo, 1, w.fault), (w.hi, -1, w.fault)])
        .collect();
    edges.sort_by(|a, b| a.0.total_cmp(&b.0).then(b.1.cmp(&a.1)));
    let mut down = 0i64;
    for (t, d, fault) in edges {
        down += i64::from(d);
        if d > 0 && down >= n_agents as i64 {
            let (spec, n) = (specs[fault].text.clone(), n_agents);
            return Err(FaultError::NoLiveAgent { spec, t, n });
        }
    }
    let key = |p: &Planned| (!p.step.takes_down(), p.fault);
    out.sort_by(|a, b| a.t.total_cmp(&b.t).then(key(a).cmp(&key(b))));
    Ok(out)
}

/// `count` random valid spec strings over a run (for a soak test): a mix of kill..T2 (respawn), stop..T2 and restart on single agents (agent=ID) and agents=K with small K, all times in [0.1·t_final, 0.9·t_final], deterministic in `seed`, and such that `plan` accepts them.
///
/// Accepted by `plan` for any planning seed: specs are grouped into batches whose agent counts
/// add up to at most N−1 (explicit ids distinct within a batch), and each batch lives in its
/// own time slot, so no two batches overlap. Times sit on a decimal grid (3 digits for
/// ordinary runs) so the strings stay short. Empty if N < 2 (no fault can keep one agent up)
/// or t_final is not a positive, representable time.
pub fn random_specs(n_agents: usize, t_final: f64, count: usize, seed: u64) -> Vec<String> {
    if n_agents < 2 || !(t_final.is_finite() && t_final > 0.0) {
        return Vec::new();
    }
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x5EED_FA17);
    let budget = n_agents - 1;
    let (mut drawn, mut batch, mut used) = (Vec::with_capacity(count), 0u64, 0usize);
    for _ in 0..count {
        let action = below(&mut rng, 3);
        let k = (below(&mut rng, 2) == 1).then(|| 1 + below(&mut rng, budget.min(3) as u64));
        let c = k.unwrap_or(1) as usize;
        if used + c > budget {
            (batch, used) = (batch + 1, 0);
        }
        used += c;
        drawn.push((action, k, batch));
    }
    let slots = batch + 1;
    let digits = ((slots as f64 / (0.8 * t_final)).log10().ceil() + 3.0).clamp(3.0, 15.0);
    let scale = 10f64.powi(digits as i32);
    let lo = ((0.1 * t_final * scale).ceil() as u64).saturating_add(1);
    let hi = ((0.9 * t_final * scale).floor() as u64).saturating_sub(1);
    let width = hi.saturating_sub(lo) / slots;
    if width < 3 || hi > 1 << 52 {
        return Vec::new(); // ticks beyond f64's integers: T < T2 may not survive printing
    }
    let time = |tick: u64| tick as f64 / scale;
    let ids = 0..n_agents.min(u32::MAX as usize) as u32;
    let (mut free, mut current): (Vec<u32>, _) = (Vec::new(), u64::MAX);
    let mut out = Vec::with_capacity(count);
    for (action, k, b) in drawn {
        if b != current {
            free = ids.clone().collect();
            current = b;
        }
        // The slot's last tenth stays empty, so consecutive slots never touch.
        let (a, e) = (lo + b * width, lo + b * width + width * 9 / 10);
        let t = a + below(&mut rng, (e - a) / 2 + 1);
        let t2 = t + 1 + below(&mut rng, e - t);
        let target = match k {
            Some(k) => format!("agents={k}"),
            None => {
                let i = below(&mut rng, free.len() as u64) as usize;
                format!("agent={}", free.swap_remove(i))
            }
        };
        out.push(match action {
            0 => format!("kill:{target}@{}..{}", time(t), time(t2)),
            1 => format!("stop:{target}@{}..{}", time(t), time(t2)),
            _ => format!("restart:{target}@{}", time(t)),
        });
    }
    out
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;

    fn parse(s: &str) -> FaultSpec {
        s.parse().unwrap()
    }
    /// Parses `specs` (separated by `;`) and plans them over t_final = 6.
    fn plan_str(specs: &str, n: usize, seed: u64) -> Result<Vec<Planned>, FaultError> {
        let specs = specs.split(';').map(str::parse);
        plan(&specs.collect::<Result<Vec<_>, _>>()?, n, 6.0, seed)
    }
    /// The agents that spec `fault` takes down.
    fn chosen(specs: &str, n: usize, seed: u64, fault: usize) -> Vec<u32> {
        let p = plan_str(specs, n, seed).unwrap().into_iter();
        let p = p.filter(|p| p.fault == fault && p.step.takes_down());
        p.filter_map(|p| p.step.agent()).collect()
    }

    #[test]
    fn parses_the_examples_and_keeps_text() {
        use {Action::*, Target::*};
        let cases = [
            ("kill:agents=10@2.0", Kill, Agents(10), 2.0, None),
            ("stop:agent=3@1.0..1.5", Stop, Agent(3), 1.0, Some(1.5)),
            (
                "kill:coordinator@3.0..3.2",
                Kill,
                Coordinator,
                3.0,
                Some(3.2),
            ),
            ("restart:agent=7@2.5", Restart, Agent(7), 2.5, None),
            ("kill:agent=1@1e-1..2", Kill, Agent(1), 0.1, Some(2.0)),
        ];
        for (text, action, target, at, until) in cases {
            let want = FaultSpec {
                text: text.into(),
                action,
                target,
                at,
                until,
            };
            assert_eq!(parse(text), want);
            assert_eq!(parse(&format!(" {text} ")).text, text);
        }
    }

    /// Each line: specs `;`-separated, `|`, a part of the message (10 agents, t_final = 6).
    const ERRORS: &str = r#"
        explode:agent=1@2 | "explode:agent=1@2": unknown action "explode" (allowed: kill, stop, restart)
        kill:robot=1@2 | unknown target "robot=1" (allowed: agent=ID, agents=COUNT, coordinator)
        kill:agent=x@2 | malformed agent id "x" (expected a non-negative integer)
        kill:agents=-1@2 | malformed agent count "-1" (expected a non-negative integer)
        kill:agent=1@two | "kill:agent=1@two": malformed start time T "two" (expected a number
        stop:agent=1@1.. | malformed end time T2 "" (expected a number
        kill:agent=1 | missing '@' (expected ACTION:TARGET@T[..T2])
        kill@1 | missing ':' (expected ACTION:TARGET@T[..T2])
        kill:agent=12@1 | agent id 12 out of range 0..10 (swarm.agents = 10)
        kill:agent=1@6 | "kill:agent=1@6": start time T 6 out of range [0, 6) (plant.t_final = 6)
        kill:agent=1@-1 | start time T -1 out of range [0, 6)
        kill:agent=1@inf | start time T inf out of range [0, 6)
        stop:agent=1@2..1 | end time T2 1 out of range (2, 6] (after T, at most plant.t_final = 6)
        stop:agent=1@2..7 | end time T2 7 out of range (2, 6]
        kill:agents=0@2 | agent count 0 out of range 1..=10
        kill:agents=11@2 | agent count 11 out of range 1..=10 (agents up during [2, end of run))
        stop:agent=0@1..3;kill:agents=10@2 | agent count 10 out of range 1..=9 (agents up during
        stop:coordinator@2 | stop of the coordinator needs an end time T2
        kill:agent=3@1;stop:agent=3@2..3 | "stop:agent=3@2..3": agent 3 is already down or stopped during [1, end of run) by --fault "kill:agent=3@1"
        restart:agent=3@2;kill:agent=3@1..2 | "kill:agent=3@1..2": agent 3 is already down or stopped during [2, 2] by --fault "restart:agent=3@2"
        kill:coordinator@1..2;stop:coordinator@2..3 | "stop:coordinator@2..3": overlaps --fault "kill:coordinator@1..2" during [2, 3]
        kill:agents=9@1;restart:agent=9@2 | "restart:agent=9@2": no agent would be up at t = 2
        kill:agents=10@1 | up at t = 1 (at least one of swarm.agents = 10 must stay live)"#;

    #[test]
    fn errors_name_the_part_and_the_range() {
        for line in ERRORS.lines().skip(1) {
            let (specs, want) = line.trim().split_once(" | ").unwrap();
            let e = plan_str(specs, 10, 1).unwrap_err().to_string();
            assert!(
                e.starts_with("--fault \"") && e.contains(want),
                "{e}\nwant {want}"
            );
        }
        let e = plan_str("kill:agent=200@2", 100, 1)
            .unwrap_err()
            .to_string();
        let want = "agent id 200 out of range 0..100 (swarm.agents = 100)";
        assert_eq!(e, format!("--fault \"kill:agent=200@2\": {want}"));
    }

    /// Each line: specs, `=>`, the planned steps as `t step` (10 agents, t_final = 6).
    const PLANS: &str = "
        kill:agent=2@1..2 => 1 SIGKILL agent 2, 2 respawn agent 2
        kill:agent=2@1 => 1 SIGKILL agent 2
        stop:agent=2@1..2 => 1 SIGSTOP agent 2, 2 SIGCONT agent 2
        stop:agent=2@1 => 1 SIGSTOP agent 2
        restart:agent=7@2.5 => 2.5 SIGKILL agent 7, 2.5 respawn agent 7
        restart:agent=2@1..2 => 1 SIGKILL agent 2, 2 respawn agent 2
        kill:agent=1@1..2.5;restart:agent=7@2.5 => 1 SIGKILL agent 1, 2.5 SIGKILL agent 7, 2.5 respawn agent 1, 2.5 respawn agent 7
        stop:agent=1@2..3;kill:agent=2@1..2 => 1 SIGKILL agent 2, 2 SIGSTOP agent 1, 2 respawn agent 2, 3 SIGCONT agent 1
        kill:coordinator@3.0..3.2;restart:coordinator@4 => 3 SIGKILL coordinator, 3.2 respawn coordinator, 4 SIGKILL coordinator, 4 respawn coordinator
        stop:coordinator@1..2;kill:coordinator@5 => 1 SIGSTOP coordinator, 2 SIGCONT coordinator, 5 SIGKILL coordinator";

    #[test]
    fn expands_each_action_kills_before_spawns_at_equal_t() {
        for line in PLANS.lines().skip(1) {
            let (specs, want) = line.trim().split_once(" => ").unwrap();
            let got: Vec<String> = plan_str(specs, 10, 1)
                .unwrap()
                .iter()
                .map(|p| format!("{} {}", p.t, p.step))
                .collect();
            assert_eq!(got.join(", "), want, "{specs}");
        }
    }

    #[test]
    fn agents_k_is_distinct_seeded_and_avoids_down_agents() {
        let a = chosen("kill:agents=10@2.0", 100, 7, 0);
        let mut d = a.clone();
        d.dedup(); // plan sorts them
        assert_eq!((a.len(), d.len()), (10, 10));
        assert_eq!(a, chosen("kill:agents=10@2.0", 100, 7, 0));
        assert_ne!(a, chosen("kill:agents=10@2.0", 100, 8, 0));
        // 12 agents: 7 stopped throughout, 5 killed at 1, so the last 5 come from the other 6.
        let specs = "kill:agents=5@1;stop:agent=7@0.5..5;kill:agents=5@2..3";
        for seed in 0..20 {
            let mut all = [chosen(specs, 12, seed, 0), chosen(specs, 12, seed, 2)].concat();
            all.push(7);
            all.sort_unstable();
            all.dedup();
            assert_eq!(all.len(), 11, "seed {seed}");
        }
    }

    #[test]
    fn random_specs_are_accepted() {
        for s in 0..10 {
            let texts = random_specs(50, 6.0, 20, s);
            assert_eq!((texts.len(), &texts), (20, &random_specs(50, 6.0, 20, s)));
            let specs: Vec<FaultSpec> = texts.iter().map(|t| parse(t)).collect();
            let times = specs
                .iter()
                .flat_map(|sp| [Some(sp.at), sp.until])
                .flatten();
            assert!(
                times.into_iter().all(|t| (0.6..=5.4).contains(&t)),
                "{texts:?}"
            );
            for seed in [s, s + 1000] {
                plan(&specs, 50, 6.0, seed).unwrap_or_else(|e| panic!("{e}: {texts:?}"));
            }
        }
        let small = random_specs(3, 1.0, 30, 5);
        assert_eq!(small.len(), 30);
        let specs: Vec<FaultSpec> = small.iter().map(|t| parse(t)).collect();
        assert!(plan(&specs, 3, 1.0, 9).is_ok(), "{small:?}");
        assert!(random_specs(1, 6.0, 5, 1).is_empty());
    }
}
