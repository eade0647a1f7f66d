//! A load generator shared by the benches: `n` cp-1khz sessions stepped at
//! 100 Hz by independent plants in this process, each action judged late when
//! it answers its state more than 10 ms (one period) after it was sent, or
//! never. Counters are sampled in windows, with the CPU time and the resident
//! memory of the daemons, so one run serves both a ramp and a soak.

use std::collections::{HashMap, VecDeque};
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::{Duration, Instant};

use sac_client::{Client, Event, Gateway, GatewayEvent, PlantId, PlantState, Session, SessionRequest};

/// The period of every plant, and the bound that makes an action late.
pub const PERIOD: Duration = Duration::from_millis(10);

/// A level is sustained while fewer than this percentage of its actions are late.
pub const LATE_LIMIT_PCT: f64 = 0.1;

/// The `p`-th percentile (0-100, nearest rank: `sac_proto::stats`) of `v`
/// (sorted in place), 0 if empty.
pub fn pct(v: &mut [f64], p: f64) -> f64 {
    sac_proto::stats::sort(v);
    sac_proto::stats::percentile(v, p).unwrap_or(0.0)
}

/// CPU seconds (user + system) a process has used, from /proc.
pub fn cpu_s(pid: u32) -> f64 {
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).unwrap_or_default();
    let fields: Vec<&str> = stat.rsplit(')').next().unwrap_or("").split_whitespace().collect();
    let ticks = |i: usize| fields.get(i).and_then(|v| v.parse::<f64>().ok()).unwrap_or(0.0);
    (ticks(11) + ticks(12)) / 100.0
}

/// Resident memory of a process in KiB (VmRSS), from /proc.
pub fn rss_kib(pid: u32) -> u64 {
    std::fs::read_to_string(format!("/proc/{pid}/status"))
        .unwrap_or_default()
        .lines()
        .find_map(|l| l.strip_prefix("VmRSS:"))
        .and_then(|v| v.split_whitespace().next()?.parse().ok())
        .unwrap_or(0)
}

/// A cp-1khz trajectory sampled every `every` seconds, for realistic states.
pub fn states(every: f64, n: usize) -> Vec<Vec<f64>> {
    let c = sac_cases::case("cp-1khz").expect("cp-1khz");
    let trace = sac_cases::run_in_process(&c.setup()).expect("cp-1khz runs");
    let stride = (every / 0.001).round() as usize;
    trace
        .steps
        .iter()
        .step_by(stride.max(1))
        .take(n)
        .map(|s| s.x.clone())
        .collect()
}

/// Step `k` of a fleet stepped in lockstep at time `t`: plant `p`'s state is
/// `xs[(p · stride + k) mod len]`, numbered `k + 1`, so each plant walks the
/// states from its own offset and a mixed-up answer shows.
pub fn lockstep_batch<'a>(
    plants: &[PlantId],
    k: u64,
    t: f64,
    xs: &'a [Vec<f64>],
    stride: usize,
) -> Vec<PlantState<'a>> {
    plants
        .iter()
        .map(|&p| PlantState {
            plant: p,
            seq: k + 1,
            t,
            x: &xs[(p.0 * stride + k as usize) % xs.len()],
            q: 0,
        })
        .collect()
}

/// One window of a run.
#[derive(Clone, Debug, Default)]
pub struct Window {
    /// Seconds since the plants started, at the window's end.
    pub t: f64,
    /// States sent in the window.
    pub sent: u64,
    /// Actions received in the window.
    pub received: u64,
    /// Late actions counted in the window (late arrivals and, at the end, the missing).
    pub late: u64,
    /// Daemons' CPU use over the window (1.0 = one core).
    pub daemons_cpu: f64,
    /// This process's CPU use over the window.
    pub own_cpu: f64,
    /// Each daemon's resident memory at the window's end, KiB.
    pub rss_kib: Vec<u64>,
}

/// A whole run.
#[derive(Clone, Debug, Default)]
pub struct Run {
    /// Sessions.
    pub sessions: usize,
    /// Seconds the plants ran.
    pub seconds: f64,
    /// Totals over the run (its `t` is the run's length).
    pub total: Window,
    /// State-to-action round trips, ms: p50 and p99.
    pub p50_ms: f64,
    /// See `p50_ms`.
    pub p99_ms: f64,
    /// See `p50_ms`.
    pub p999_ms: f64,
    /// The windows, in order.
    pub windows: Vec<Window>,
    /// Sessions per server at the start (placement).
    pub placement: Vec<(String, usize)>,
}

impl Run {
    /// CPU time per state sent, µs: of the daemons, and of this process (the
    /// plants: the SDK and the load generator).
    pub fn cpu_us_per_state(&self) -> (f64, f64) {
        let rate = self.total.sent as f64 / self.total.t.max(1e-9);
        let per = |cores: f64| cores / rate.max(1.0) * 1e6;
        (per(self.total.daemons_cpu), per(self.total.own_cpu))
    }

    /// Late actions as a percentage of states sent.
    pub fn late_pct(&self) -> f64 {
        100.0 * self.total.late as f64 / self.total.sent.max(1) as f64
    }
}

/// How the plants reach the daemons.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum Drive {
    /// Each plant on its own session's keys, one task per plant (what a
    /// process running one plant does).
    #[default]
    Sessions,
    /// All plants on a server through one [`Gateway`]: the states due in the
    /// same millisecond go in one batch, their actions come back batched
    /// (what a fleet's gateway does).
    Gateway,
    /// As [`Drive::Gateway`], but every plant's state of a period in one
    /// batch (a fleet stepped in lockstep, as a simulation farm is): the
    /// same states per second in a tenth of the messages.
    Lockstep,
}

impl std::str::FromStr for Drive {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "sessions" => Ok(Drive::Sessions),
            "gateway" => Ok(Drive::Gateway),
            "lockstep" => Ok(Drive::Lockstep),
            _ => Err(format!("{s:?}: expected sessions, gateway or lockstep")),
        }
    }
}

impl std::fmt::Display for Drive {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Drive::Sessions => "sessions",
            Drive::Gateway => "gateway",
            Drive::Lockstep => "lockstep",
        })
    }
}

#[derive(Default)]
struct Counters {
    sent: AtomicU64,
    received: AtomicU64,
    late: AtomicU64,
}

/// Runs `n` sessions for `seconds`, sampling every `window` seconds the
/// counters, the CPU use of `daemons` and of this process, and the daemons'
/// RSS. `progress` is called with each window as it closes.
pub async fn run(
    client: &Client,
    n: usize,
    drive: Drive,
    seconds: f64,
    window: f64,
    daemons: &[u32],
    mut progress: impl FnMut(&Window),
) -> Run {
    let xs = Arc::new(states(0.01, 1000));
    let counters = Arc::new(Counters::default());
    let lat = Arc::new(std::sync::Mutex::new(Vec::<f64>::new()));
    let mut sessions = Vec::with_capacity(n);
    for _ in 0..n {
        let req = SessionRequest::new("cart-pendulum-reduced")
            .preset("paper-1khz")
            .set("sac.sample_time", 0.01)
            .set("server.adapt_t_calc", false)
            .lease_ms(30_000);
        sessions.push(client.create(req).await.expect("session"));
    }
    let mut placement: HashMap<String, usize> = HashMap::new();
    for s in &sessions {
        *placement.entry(s.info().server.clone()).or_default() += 1;
    }
    let mut placement: Vec<(String, usize)> = placement.into_iter().collect();
    placement.sort();
    let start = tokio::time::Instant::now() + Duration::from_millis(200);
    let end = start + Duration::from_secs_f64(seconds);
    let tasks = match drive {
        Drive::Sessions => sessions
            .into_iter()
            .enumerate()
            .map(|(i, s)| tokio::spawn(plant(i, s, start, end, counters.clone(), lat.clone(), xs.clone())))
            .collect::<Vec<_>>(),
        Drive::Gateway | Drive::Lockstep => {
            let slot = if drive == Drive::Lockstep {
                PERIOD
            } else {
                Duration::from_millis(1)
            };
            let mut by_server: HashMap<String, Vec<(usize, Session)>> = HashMap::new();
            for (i, s) in sessions.into_iter().enumerate() {
                by_server.entry(s.server().to_string()).or_default().push((i, s));
            }
            let mut tasks = vec![];
            for (server, plants) in by_server {
                let mut gw = Gateway::open(client, &server).await.expect("gateway");
                let mut index = Vec::with_capacity(plants.len());
                for (i, s) in plants {
                    gw.add(s).await.expect("plant");
                    index.push(i);
                }
                tasks.push(tokio::spawn(fleet(
                    gw,
                    index,
                    slot,
                    start,
                    end,
                    counters.clone(),
                    lat.clone(),
                    xs.clone(),
                )));
            }
            tasks
        }
    };
    let own = std::process::id();
    let cpu = || (daemons.iter().map(|&p| cpu_s(p)).sum::<f64>(), cpu_s(own));
    let snapshot = |c: &Counters| {
        (
            c.sent.load(Ordering::Relaxed),
            c.received.load(Ordering::Relaxed),
            c.late.load(Ordering::Relaxed),
        )
    };
    tokio::time::sleep_until(start).await;
    let (t0, cpu0) = (Instant::now(), cpu());
    let (mut last_t, mut last_cpu, mut last) = (t0, cpu0, snapshot(&counters));
    let mut windows = Vec::new();
    let window = Duration::from_secs_f64(window.max(0.1));
    let mut close_window = |done: bool, last_t: &mut Instant, last_cpu: &mut (f64, f64), last: &mut (u64, u64, u64)| {
        let now = Instant::now();
        let (c, s) = (cpu(), snapshot(&counters));
        let dt = now.duration_since(*last_t).as_secs_f64().max(1e-9);
        let w = Window {
            t: now.duration_since(t0).as_secs_f64(),
            sent: s.0 - last.0,
            received: s.1 - last.1,
            late: s.2 - last.2,
            daemons_cpu: (c.0 - last_cpu.0) / dt,
            own_cpu: (c.1 - last_cpu.1) / dt,
            rss_kib: daemons.iter().map(|&p| rss_kib(p)).collect(),
        };
        if !done {
            progress(&w);
        }
        (*last_t, *last_cpu, *last) = (now, c, s);
        w
    };
    let mut next = tokio::time::Instant::now() + window;
    while next < end {
        tokio::time::sleep_until(next).await;
        windows.push(close_window(false, &mut last_t, &mut last_cpu, &mut last));
        next += window;
    }
    for t in tasks {
        let _ = t.await;
    }
    // The tail: the last partial window and what the plants counted at the end.
    let tail = close_window(true, &mut last_t, &mut last_cpu, &mut last);
    if tail.sent > 0 || windows.is_empty() {
        windows.push(tail);
    } else if let Some(w) = windows.last_mut() {
        w.received += tail.received;
        w.late += tail.late;
    }
    let total_s = t0.elapsed().as_secs_f64().max(1e-9);
    let c = cpu();
    let total = Window {
        t: total_s,
        sent: counters.sent.load(Ordering::Relaxed),
        received: counters.received.load(Ordering::Relaxed),
        late: counters.late.load(Ordering::Relaxed),
        daemons_cpu: (c.0 - cpu0.0) / total_s,
        own_cpu: (c.1 - cpu0.1) / total_s,
        rss_kib: daemons.iter().map(|&p| rss_kib(p)).collect(),
    };
    let mut v = lat.lock().unwrap_or_else(|p| p.into_inner()).clone();
    Run {
        sessions: n,
        seconds,
        total,
        p50_ms: pct(&mut v, 50.0),
        p99_ms: pct(&mut v, 99.0),
        p999_ms: pct(&mut v, 99.9),
        windows,
        placement,
    }
}

/// Where a ramp ended.
#[derive(Clone, Copy, Debug, Default)]
pub struct Ramp {
    /// The largest level sustained (0 if none).
    pub sustained: usize,
    /// The first level over [`LATE_LIMIT_PCT`], with its late percentage
    /// (`None`: every level was sustained).
    pub first_late: Option<(usize, f64)>,
}

/// Runs `levels` in turn, `seconds` each, until one has more than
/// [`LATE_LIMIT_PCT`] late; `on_level` sees every run as it ends.
pub async fn ramp(
    client: &Client,
    levels: &[usize],
    drive: Drive,
    seconds: f64,
    daemons: &[u32],
    mut on_level: impl FnMut(&Run),
) -> Ramp {
    let mut out = Ramp::default();
    for &n in levels {
        let r = run(client, n, drive, seconds, seconds, daemons, |_| {}).await;
        on_level(&r);
        if r.late_pct() < LATE_LIMIT_PCT {
            out.sustained = n;
        } else {
            out.first_late = Some((n, r.late_pct()));
            break;
        }
        // Let the closed sessions' traffic drain before the next level.
        tokio::time::sleep(Duration::from_millis(500)).await;
    }
    out
}

/// One plant on its own session: a state every period at its own phase,
/// every action timed against its state.
async fn plant(
    i: usize,
    s: Session,
    start: tokio::time::Instant,
    end: tokio::time::Instant,
    c: Arc<Counters>,
    lat: Arc<std::sync::Mutex<Vec<f64>>>,
    xs: Arc<Vec<Vec<f64>>>,
) {
    // Spread the plants over the period, as independent plants would be.
    let offset = Duration::from_micros((i as u64 * 9973) % PERIOD.as_micros() as u64);
    let mut tick = tokio::time::interval_at(start + offset, PERIOD);
    tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
    let mut pending: HashMap<u64, Instant> = HashMap::new();
    let mut k = 0u64;
    let mut mine = vec![];
    let late = PERIOD.as_secs_f64();
    loop {
        tokio::select! {
            at = tick.tick() => {
                if at >= end { break; }
                k += 1;
                let x = &xs[(k as usize + i) % xs.len()];
                // Timed before the publish, whose await can outlast the
                // answer itself under load: a clock read after it leaves
                // that wait out, and the round trip can look shorter than
                // the server's own state-to-action latency.
                let sent_at = Instant::now();
                if s.publish(k, k as f64 * late, x, 0).await.is_ok() {
                    c.sent.fetch_add(1, Ordering::Relaxed);
                    pending.insert(k, sent_at);
                }
                // A state unanswered for a second is lost: count it now
                // (a soak's windows must not wait for the end).
                pending.retain(|_, t| {
                    let lost = t.elapsed() > Duration::from_secs(1);
                    if lost { c.late.fetch_add(1, Ordering::Relaxed); }
                    !lost
                });
            }
            ev = s.next_event() => match ev {
                Ok(Event::Action(a)) => if let Some(t) = pending.remove(&a.seq) {
                    let dt = t.elapsed().as_secs_f64();
                    c.received.fetch_add(1, Ordering::Relaxed);
                    if dt > late { c.late.fetch_add(1, Ordering::Relaxed); }
                    if mine.len() < 100_000 { mine.push(dt * 1e3); }
                },
                Ok(_) => {}
                Err(_) => break,
            },
        }
    }
    // Let in-flight answers land, then count what never came as late.
    let grace = tokio::time::Instant::now() + Duration::from_millis(100);
    while !pending.is_empty() {
        match tokio::time::timeout_at(grace, s.next_event()).await {
            Ok(Ok(Event::Action(a))) => {
                if let Some(t) = pending.remove(&a.seq) {
                    c.received.fetch_add(1, Ordering::Relaxed);
                    c.late
                        .fetch_add((t.elapsed().as_secs_f64() > late) as u64, Ordering::Relaxed);
                }
            }
            Ok(Ok(_)) => {}
            _ => break,
        }
    }
    c.late.fetch_add(pending.len() as u64, Ordering::Relaxed);
    lat.lock().unwrap_or_else(|p| p.into_inner()).extend(mine);
    let _ = s.close().await;
}

/// The plants of one server through one gateway: every `slot`, one batch
/// with the states of the plants whose phase falls in it (the same phases
/// as [`plant`]'s; a slot of a whole period puts every plant in one batch),
/// and every batch of actions taken in one wake-up.
#[allow(clippy::too_many_arguments)]
async fn fleet(
    gw: Gateway,
    index: Vec<usize>,
    slot_len: Duration,
    start: tokio::time::Instant,
    end: tokio::time::Instant,
    c: Arc<Counters>,
    lat: Arc<std::sync::Mutex<Vec<f64>>>,
    xs: Arc<Vec<Vec<f64>>>,
) {
    let slots = (PERIOD.as_micros() / slot_len.as_micros()).max(1) as usize;
    // Plants by the slot their phase falls in.
    let mut by_slot: Vec<Vec<usize>> = vec![vec![]; slots];
    for (p, &i) in index.iter().enumerate() {
        let offset = (i as u64 * 9973) % PERIOD.as_micros() as u64;
        by_slot[((offset / slot_len.as_micros() as u64) as usize).min(slots - 1)].push(p);
    }
    let mut tick = tokio::time::interval_at(start, slot_len);
    tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
    let mut pending: Vec<VecDeque<(u64, Instant)>> = vec![VecDeque::new(); index.len()];
    let mut k = vec![0u64; index.len()];
    let mut mine = vec![];
    let mut events = vec![];
    let mut states = vec![];
    let late = PERIOD.as_secs_f64();
    let mut slot = 0usize;
    let take = |events: &mut Vec<GatewayEvent>, pending: &mut Vec<VecDeque<(u64, Instant)>>, mine: &mut Vec<f64>| {
        for ev in events.drain(..) {
            if let GatewayEvent::Action(PlantId(p), a) = ev
                && let Some(at) = pending[p].iter().position(|&(seq, _)| seq == a.seq)
            {
                let (_, t) = pending[p].remove(at).expect("found");
                let dt = t.elapsed().as_secs_f64();
                c.received.fetch_add(1, Ordering::Relaxed);
                if dt > late {
                    c.late.fetch_add(1, Ordering::Relaxed);
                }
                if mine.len() < 100_000 {
                    mine.push(dt * 1e3);
                }
            }
        }
    };
    loop {
        tokio::select! {
            at = tick.tick() => {
                if at >= end { break; }
                let sent_at = Instant::now();
                states.clear();
                for &p in &by_slot[slot] {
                    k[p] += 1;
                    let x = &xs[(k[p] as usize + index[p]) % xs.len()];
                    states.push(PlantState { plant: PlantId(p), seq: k[p], t: k[p] as f64 * late, x, q: 0 });
                    // A state unanswered for a second is lost.
                    while let Some(&(_, t)) = pending[p].front() && t.elapsed() > Duration::from_secs(1) {
                        pending[p].pop_front();
                        c.late.fetch_add(1, Ordering::Relaxed);
                    }
                }
                slot = (slot + 1) % slots;
                if !states.is_empty() && gw.publish(&states).await.is_ok() {
                    c.sent.fetch_add(states.len() as u64, Ordering::Relaxed);
                    for st in &states {
                        pending[st.plant.0].push_back((st.seq, sent_at));
                    }
                }
            }
            r = gw.next_events(&mut events) => match r {
                Ok(()) => take(&mut events, &mut pending, &mut mine),
                Err(_) => break,
            },
        }
    }
    let grace = tokio::time::Instant::now() + Duration::from_millis(100);
    while pending.iter().any(|p| !p.is_empty()) {
        match tokio::time::timeout_at(grace, gw.next_events(&mut events)).await {
            Ok(Ok(())) => take(&mut events, &mut pending, &mut mine),
            _ => break,
        }
    }
    let missing: usize = pending.iter().map(VecDeque::len).sum();
    c.late.fetch_add(missing as u64, Ordering::Relaxed);
    lat.lock().unwrap_or_else(|p| p.into_inner()).extend(mine);
    let _ = gw.close().await;
}
