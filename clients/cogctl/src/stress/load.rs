//! `cogctl load`: a team's sustained traffic. N robots each send a coded
//! delta of `--nodes` nodes at R Hz, while operators ask Q queries a second,
//! for T seconds; it reports errors, throughput, and p50/p99 latency of
//! ingest and query. Loopback only, bounded in size and time, and it stops
//! by itself: a drill, not a weapon. By default it starts its own server in
//! this process on a fresh database.

use std::path::PathBuf;
use std::sync::Arc;
use std::time::{Duration, Instant};

use anyhow::{Context, bail};
use clap::Args;
use cograph_client::Client;
use cograph_core::shipped;
use cograph_core::wire::api::QueryRequest;
use cograph_server::store::Durability;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::Serialize;
use tokio::sync::Mutex;

use super::workload::workload;
use crate::local_server::LocalServer;

/// Most robots, Hz, queries per second and seconds `cogctl load` takes.
pub(crate) const MAX_ROBOTS: usize = 256;
const MAX_RATE: f64 = 100.0;
const MAX_QPS: f64 = 2000.0;
const MAX_SECONDS: f64 = 600.0;

/// Options of `cogctl load`.
#[derive(Args, Debug)]
pub struct LoadArgs {
    /// Robots streaming at once (at most 256).
    #[arg(long, default_value_t = 16)]
    pub robots: usize,
    /// Deltas per second per robot (at most 100).
    #[arg(long, default_value_t = 10.0)]
    pub rate: f64,
    /// Nodes per delta.
    #[arg(long, default_value_t = 50)]
    pub nodes: usize,
    /// Queries per second, all robots' maps together (at most 2000; 0 for none).
    #[arg(long, default_value_t = 50.0)]
    pub qps: f64,
    /// How long, in seconds (at most 600).
    #[arg(long, default_value_t = 60.0)]
    pub seconds: f64,
    /// A running service to load (loopback only; default: a fresh one in this process).
    #[arg(long)]
    pub server: Option<String>,
    /// Access token for --server.
    #[arg(long, env = "COGRAPH_TOKEN", hide_env_values = true)]
    pub token: Option<String>,
    /// A standby of --server (another instance on its PostgreSQL database):
    /// how long after the writer answered a delta the standby's map holds
    /// it (its `/v1/robots` asked every 10 ms) is reported as `lag`.
    #[arg(long, requires = "server")]
    pub standby: Option<String>,
    /// Durability of the in-process server's database: full (fsync per
    /// delta) or normal (see the README's Security and durability).
    #[arg(long, default_value = "full", value_parser = ["full", "normal"])]
    pub durability: String,
    /// Seed of the house and the queries.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Also write the report as JSON here.
    #[arg(long)]
    pub json: Option<PathBuf>,
}

/// Latency and outcome of one kind of request.
#[derive(Debug, Default, Serialize)]
pub struct Side {
    /// Requests sent.
    pub sent: usize,
    /// Answered 2xx.
    pub ok: usize,
    /// Anything else (the first few are in `first_errors`).
    pub errors: usize,
    /// Answered 2xx per second of the run.
    pub per_second: f64,
    /// Median latency, ms.
    pub p50_ms: f64,
    /// 99th percentile latency, ms.
    pub p99_ms: f64,
    /// Slowest, ms.
    pub max_ms: f64,
    /// Up to five error messages.
    pub first_errors: Vec<String>,
}

/// What `cogctl load` measured.
#[derive(Debug, Serialize)]
pub struct LoadReport {
    /// Robots.
    pub robots: usize,
    /// Hz per robot.
    pub rate: f64,
    /// Nodes per delta.
    pub nodes: usize,
    /// Queries per second asked for.
    pub qps: f64,
    /// Seconds the run lasted.
    pub seconds: f64,
    /// Uploads.
    pub ingest: Side,
    /// Queries.
    pub query: Side,
    /// Global nodes at the end.
    pub map_nodes: usize,
    /// With --standby: from the writer's answer to the standby's map
    /// holding the delta (`ok`: deltas seen there; `errors`: not seen by
    /// the end).
    pub lag: Option<Side>,
}

#[derive(Default)]
struct Samples {
    ms: Vec<f64>,
    errors: Vec<String>,
}

impl Samples {
    fn record<T, E: std::fmt::Display>(&mut self, started: Instant, r: Result<T, E>) {
        match r {
            Ok(_) => self.ms.push(started.elapsed().as_secs_f64() * 1e3),
            Err(e) => self.errors.push(e.to_string()),
        }
    }

    fn side(mut self, seconds: f64) -> Side {
        self.ms.sort_by(f64::total_cmp);
        let at = |q: f64| percentile(&self.ms, q);
        Side {
            sent: self.ms.len() + self.errors.len(),
            ok: self.ms.len(),
            errors: self.errors.len(),
            per_second: self.ms.len() as f64 / seconds,
            p50_ms: at(0.50),
            p99_ms: at(0.99),
            max_ms: self.ms.last().copied().unwrap_or(0.0),
            first_errors: self.errors.into_iter().take(5).collect(),
        }
    }
}

/// The nearest-rank `q`-quantile of sorted samples (0 when there are none).
pub(crate) fn percentile(sorted: &[f64], q: f64) -> f64 {
    if sorted.is_empty() {
        return 0.0;
    }
    let i = ((sorted.len() as f64 * q).ceil() as usize).clamp(1, sorted.len()) - 1;
    sorted[i]
}

fn check(args: &LoadArgs) -> anyhow::Result<()> {
    if args.robots == 0 || args.robots > MAX_ROBOTS {
        bail!("--robots: 1 to {MAX_ROBOTS}");
    }
    if !(args.rate > 0.0 && args.rate <= MAX_RATE) {
        bail!("--rate: above 0, at most {MAX_RATE}");
    }
    if !(0.0..=MAX_QPS).contains(&args.qps) {
        bail!("--qps: 0 to {MAX_QPS}");
    }
    if !(args.seconds > 0.0 && args.seconds <= MAX_SECONDS) {
        bail!("--seconds: above 0, at most {MAX_SECONDS}");
    }
    if args.nodes == 0 || args.nodes > 1000 {
        bail!("--nodes: 1 to 1000");
    }
    if let Some(url) = &args.server {
        let host = url
            .split("://")
            .nth(1)
            .unwrap_or(url)
            .split('/')
            .next()
            .unwrap_or("");
        let host = host.rsplit_once(':').map_or(host, |(h, _)| h);
        if !matches!(host, "127.0.0.1" | "localhost" | "[::1]" | "::1") {
            bail!("--server {url}: cogctl load only loads a service on this machine (loopback)");
        }
    }
    Ok(())
}

/// Runs `cogctl load`.
pub fn run(args: LoadArgs) -> anyhow::Result<()> {
    check(&args)?;
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()?;
    let report = runtime.block_on(load(&args))?;
    println!("{}", render(&report));
    if let Some(path) = &args.json {
        std::fs::write(path, serde_json::to_vec_pretty(&report)?)
            .with_context(|| format!("writing {}", path.display()))?;
    }
    Ok(())
}

fn render(r: &LoadReport) -> String {
    let line = |name: &str, s: &Side| {
        format!(
            "| {name} | {} | {} | {} | {:.1}/s | {:.1} ms | {:.1} ms | {:.1} ms |",
            s.sent, s.ok, s.errors, s.per_second, s.p50_ms, s.p99_ms, s.max_ms
        )
    };
    let lag = r
        .lag
        .as_ref()
        .map_or_else(String::new, |l| format!("\n{}", line("standby lag", l)));
    format!(
        "{} robots at {} Hz ({}-node coded deltas) and {} queries/s for {:.0} s; {} global nodes at the end\n\
         | | sent | ok | errors | throughput | p50 | p99 | max |\n|---|---|---|---|---|---|---|---|\n{}\n{}{lag}",
        r.robots,
        r.rate,
        r.nodes,
        r.qps,
        r.seconds,
        r.map_nodes,
        line("ingest", &r.ingest),
        line("query", &r.query)
    )
}

async fn load(args: &LoadArgs) -> anyhow::Result<LoadReport> {
    let per_robot = (args.rate * args.seconds).ceil() as usize + 1;
    eprintln!(
        "preparing {} robots x {per_robot} deltas of {} nodes...",
        args.robots, args.nodes
    );
    let work = Arc::new(workload(args.robots, per_robot, args.nodes, args.seed)?);
    let local = match &args.server {
        Some(_) => None,
        None => {
            let durability = match args.durability.as_str() {
                "normal" => Durability::Normal,
                _ => Durability::Full,
            };
            let config = cograph_server::ServiceConfig {
                durability,
                ..Default::default()
            };
            Some(LocalServer::start(config).await?)
        }
    };
    let client = match (&args.server, &local) {
        (Some(url), _) => Client::with_token(url.as_str(), args.token.as_deref())?,
        (None, Some(l)) => l.client.clone(),
        (None, None) => unreachable!("a local server is started when no --server is given"),
    };
    let ingest = Arc::new(Mutex::new(Samples::default()));
    let queries = Arc::new(Mutex::new(Samples::default()));
    let duration = Duration::from_secs_f64(args.seconds);
    let started = Instant::now();
    let bar = crate::robot::bar(args.seconds.ceil() as usize, "s")?;

    // Per robot, the deltas answered and when, until the standby holds them.
    let answered: Arc<Answered> = Arc::new((0..args.robots).map(|_| Default::default()).collect());
    let lag = Arc::new(Mutex::new(Samples::default()));
    let watching = Arc::new(std::sync::atomic::AtomicBool::new(true));
    let watcher = match &args.standby {
        Some(url) => Some(tokio::spawn(watch_standby(
            Client::with_token(url.as_str(), args.token.as_deref())?,
            work.clone(),
            answered.clone(),
            lag.clone(),
            watching.clone(),
        ))),
        None => None,
    };
    // Each robot: one delta every 1/R s, in order (a robot waits for its
    // answer before the next, as the agent does).
    let mut tasks = Vec::new();
    for r in 0..args.robots {
        let (client, work, ingest, answered) = (
            client.clone(),
            work.clone(),
            ingest.clone(),
            answered.clone(),
        );
        let period = Duration::from_secs_f64(1.0 / args.rate);
        // Robots are not phase-locked: each starts its own fraction of a period late.
        let phase = period.mul_f64(r as f64 / args.robots as f64);
        tasks.push(tokio::spawn(async move {
            let robot = &work.robots[r];
            let mut tick = frame_clock(phase, period);
            for body in &robot.bodies {
                tick.tick().await;
                if started.elapsed() >= duration {
                    break;
                }
                let t = Instant::now();
                let answer = client
                    .push_protobuf(robot.robot.as_str(), body.clone())
                    .await;
                if let (Ok(receipt), Ok(mut a)) = (&answer, answered[r].lock()) {
                    a.push_back((receipt.version, Instant::now()));
                }
                ingest.lock().await.record(t, answer);
            }
        }));
    }
    // Queries: open loop, each on its own task, so a slow answer does not
    // hold back the next question.
    if args.qps > 0.0 {
        let table = shipped::table();
        let (client, queries) = (client.clone(), queries.clone());
        let period = Duration::from_secs_f64(1.0 / args.qps);
        let seed = args.seed;
        tasks.push(tokio::spawn(async move {
            let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x9e3779b9);
            let mut tick = tokio::time::interval(period);
            let mut asked = Vec::new();
            while started.elapsed() < duration {
                tick.tick().await;
                let row = rng.random_range(0..table.rows.len());
                let q = QueryRequest {
                    embedding: table.embedding(row).to_vec(),
                    text: None,
                    k: 5,
                    robot: None,
                    near: None,
                    at: None,
                    exact: false,
                };
                let (client, queries) = (client.clone(), queries.clone());
                asked.push(tokio::spawn(async move {
                    let t = Instant::now();
                    let r = client.query(&q).await;
                    queries.lock().await.record(t, r);
                }));
            }
            for a in asked {
                let _ = a.await;
            }
        }));
    }
    while started.elapsed() < duration {
        tokio::time::sleep(
            Duration::from_millis(250).min(duration.saturating_sub(started.elapsed())),
        )
        .await;
        bar.set_position(started.elapsed().as_secs());
        let (i, q) = (ingest.lock().await, queries.lock().await);
        bar.set_message(format!(
            "{} deltas, {} queries, {} errors",
            i.ms.len(),
            q.ms.len(),
            i.errors.len() + q.errors.len()
        ));
    }
    for t in tasks {
        t.await.context("a load task")?;
    }
    if let Some(w) = watcher {
        // The last deltas a few seconds to show up on the standby.
        let until = Instant::now() + LAG_GRACE;
        while Instant::now() < until
            && answered
                .iter()
                .any(|a| a.lock().is_ok_and(|a| !a.is_empty()))
        {
            tokio::time::sleep(Duration::from_millis(10)).await;
        }
        watching.store(false, std::sync::atomic::Ordering::SeqCst);
        w.await.context("the standby's watcher")?;
        let unseen: usize = answered
            .iter()
            .map(|a| a.lock().map_or(0, |a| a.len()))
            .sum();
        let mut l = lag.lock().await;
        for _ in 0..unseen {
            l.errors.push(format!(
                "not on the standby {} s after the run",
                LAG_GRACE.as_secs()
            ));
        }
    }
    bar.finish_and_clear();
    let seconds = started.elapsed().as_secs_f64();
    let map_nodes = client.map(false).await?.nodes.len();
    if let Some(l) = local {
        l.stop().await?;
    }
    let take = |m: Arc<Mutex<Samples>>| async move { std::mem::take(&mut *m.lock().await) };
    Ok(LoadReport {
        robots: args.robots,
        rate: args.rate,
        nodes: args.nodes,
        qps: args.qps,
        seconds,
        ingest: take(ingest).await.side(seconds),
        query: take(queries).await.side(seconds),
        map_nodes,
        lag: match args.standby {
            Some(_) => Some(take(lag).await.side(seconds)),
            None => None,
        },
    })
}

/// Per robot, the versions the writer answered and when, oldest first,
/// until the standby shows them.
type Answered = Vec<std::sync::Mutex<std::collections::VecDeque<(u64, Instant)>>>;

/// How long after the run the standby may take to show its last deltas.
const LAG_GRACE: Duration = Duration::from_secs(5);

// Asks the standby's robots every 10 ms and takes each delta the writer
// answered, once the standby's map holds its robot at that version, as one
// lag sample (from the writer's answer to the look that found it).
async fn watch_standby(
    standby: Client,
    work: Arc<super::workload::Workload>,
    answered: Arc<Answered>,
    lag: Arc<Mutex<Samples>>,
    watching: Arc<std::sync::atomic::AtomicBool>,
) {
    let mut tick = tokio::time::interval(Duration::from_millis(10));
    tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
    while watching.load(std::sync::atomic::Ordering::SeqCst) {
        tick.tick().await;
        let Ok(list) = standby.robots().await else {
            continue;
        };
        let seen = Instant::now();
        let mut samples = Vec::new();
        for (r, robot) in work.robots.iter().enumerate() {
            let Some(v) = list
                .robots
                .iter()
                .find(|s| s.robot == robot.robot.as_str())
                .map(|s| s.version)
            else {
                continue;
            };
            if let Ok(mut a) = answered[r].lock() {
                while a.front().is_some_and(|(seq, _)| *seq <= v) {
                    if let Some((_, at)) = a.pop_front() {
                        samples.push(seen.duration_since(at).as_secs_f64() * 1e3);
                    }
                }
            }
        }
        lag.lock().await.ms.extend(samples);
    }
}

/// A robot's frame clock: a tick every `period`, the first `phase` from
/// now. After an answer that came later than the next tick, the robot sends
/// once at once (what it saw meanwhile), then on its own phase again, as
/// its sensor would. Resuming one period after a late answer instead let
/// one stall of the service (the opening's link judging, under a second)
/// line the whole team up: every robot then sent in the same few
/// milliseconds of each period.
fn frame_clock(phase: Duration, period: Duration) -> tokio::time::Interval {
    let mut tick = tokio::time::interval_at(tokio::time::Instant::now() + phase, period);
    tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
    tick
}

#[cfg(test)]
mod tests {
    use super::*;

    // A robot whose first answer takes 3.1 periods sends once at once, then
    // on its own phase again (the old clock, a period after the answer,
    // gave 20, 330, 430, 530, 630: a phase learnt from the service's stall).
    #[tokio::test(start_paused = true)]
    async fn a_late_answer_keeps_the_robot_on_its_phase() {
        let period = Duration::from_millis(100);
        let start = tokio::time::Instant::now();
        let mut tick = frame_clock(Duration::from_millis(20), period);
        let mut sent = Vec::new();
        for i in 0..5 {
            tick.tick().await;
            sent.push((tokio::time::Instant::now() - start).as_millis());
            if i == 0 {
                tokio::time::sleep(Duration::from_millis(310)).await;
            }
        }
        assert_eq!(sent, vec![20, 330, 420, 520, 620]);
    }

    #[test]
    fn percentiles_are_taken_from_the_sorted_samples() {
        let s = Samples {
            ms: (1..=100).rev().map(f64::from).collect(),
            errors: vec!["x".into()],
        };
        let side = s.side(10.0);
        assert_eq!((side.sent, side.ok, side.errors), (101, 100, 1));
        assert_eq!((side.p50_ms, side.p99_ms, side.max_ms), (50.0, 99.0, 100.0));
        assert_eq!(side.per_second, 10.0);
    }
}
