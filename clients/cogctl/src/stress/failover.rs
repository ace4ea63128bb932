//! `cogctl failover-test`: two instances of the real server binary on one
//! PostgreSQL database (README: "Outgrowing one machine"), serving several
//! maps (`default` and `site-2`, `site-3`, …; the robots are dealt to them
//! in turn). Robots stream deltas to the instance that takes them for their
//! map, turning to the other on a 503 `not_writer` or a refused connection,
//! as an agent given both addresses would. Each map has its own writer; the
//! instance writing the next map in turn is killed with SIGKILL, again and
//! again, and started again (a standby of every map then). Each kill is
//! timed until the other instance took a delta of that map (the failover);
//! after each, every delta answered 2xx must be stored and each robot's
//! graph must be its deltas applied in order. At the end no delta may be
//! stored twice, and each map's standby must equal its writer once it has
//! followed.

use std::path::PathBuf;
use std::process::Child;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, AtomicUsize, Ordering};
use std::time::{Duration, Instant};

use anyhow::{Context, bail};
use clap::Args;
use cograph_client::{Client, ClientError};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::Serialize;

use super::crash::{DrillArgs, ServerProcess, free_port, same_graph, stop_gracefully};
use super::workload::{RobotStream, Workload};

/// Options of `cogctl failover-test`.
#[derive(Args, Debug)]
pub struct FailoverArgs {
    /// The PostgreSQL database both instances share
    /// (`postgres://user@host:port/name`; it must exist and may be empty).
    #[arg(long)]
    pub db: String,
    /// How many times to kill the writer.
    #[arg(long, default_value_t = 20)]
    pub kills: usize,
    #[command(flatten)]
    pub drill: DrillArgs,
    /// The writer is killed this many milliseconds after the robots
    /// resume, at least...
    #[arg(long, default_value_t = 200)]
    pub min_ms: u64,
    /// ...and at most.
    #[arg(long, default_value_t = 1000)]
    pub max_ms: u64,
    /// The instances' `lease_ms`: a standby takes over this long after the
    /// writer stops renewing.
    #[arg(long, default_value_t = 1000)]
    pub lease_ms: u64,
    /// Maps the robots stream into (`default`, then `site-2`, …); at most
    /// the robots.
    #[arg(long, default_value_t = 3)]
    pub maps: usize,
}

// The name of map `m` of the drill.
fn map_name(m: usize) -> String {
    match m {
        0 => cograph_core::wire::MapName::DEFAULT.to_owned(),
        m => format!("site-{}", m + 1),
    }
}

/// What a failover test found.
#[derive(Debug, Default, Serialize)]
pub struct FailoverReport {
    /// SIGKILLs delivered to the writer.
    pub kills: usize,
    /// Deltas answered 2xx.
    pub acknowledged: u64,
    /// Acknowledged deltas missing afterwards (the goal is 0).
    pub lost: u64,
    /// Deltas stored more than once (the goal is 0).
    pub double_applied: u64,
    /// Checks at which a robot's stored graph was not its deltas applied in order.
    pub graph_mismatches: usize,
    /// Errors other than the failover's own (a 503, a refused connection).
    pub unexpected_errors: Vec<String>,
    /// Milliseconds from each kill to the first delta the other instance took.
    pub failover_ms: Vec<f64>,
    /// Maps the robots streamed into.
    pub maps: usize,
    /// Whether every map's standby equalled its writer once it had followed.
    pub standby_equal: bool,
    /// Milliseconds the standby took to follow at the end.
    pub follow_ms: f64,
    /// Nodes of the maps at the end, all told.
    pub map_nodes: usize,
    /// Wall time, seconds.
    pub seconds: f64,
}

impl FailoverReport {
    /// Whether every guarantee held.
    pub fn passed(&self) -> bool {
        self.lost == 0
            && self.double_applied == 0
            && self.graph_mismatches == 0
            && self.unexpected_errors.is_empty()
            && self.standby_equal
            && self.failover_ms.len() == self.kills
    }
}

/// Runs `cogctl failover-test`.
pub fn run(args: FailoverArgs) -> anyhow::Result<()> {
    let report = failover_test(&args)?;
    args.drill.conclude(
        &render(&args, &report),
        &report,
        report.passed(),
        "failover test",
    )
}

fn render(args: &FailoverArgs, r: &FailoverReport) -> String {
    let mut ms = r.failover_ms.clone();
    ms.sort_by(f64::total_cmp);
    let at = |q: f64| {
        ms.get(((ms.len() as f64 - 1.0) * q).round() as usize)
            .copied()
    };
    let show = |v: Option<f64>| v.map_or("-".into(), |v| format!("{v:.0} ms"));
    format!(
        "{} writer kills, 2 instances on one PostgreSQL database, {} maps, {} robots streaming {}-node deltas, lease {} ms, {:.1} s\n\
         acknowledged deltas: {}; lost: {}; stored twice: {}; graphs not equal to their deltas in order: {}\n\
         errors besides the failovers' own: {}\n\
         failover (kill to the other instance's first delta): p50 {}, max {}\n\
         each map's standby equals its writer after following: {} ({} nodes, followed in {:.0} ms)",
        r.kills,
        r.maps,
        args.drill.robots,
        args.drill.nodes,
        args.lease_ms,
        r.seconds,
        r.acknowledged,
        r.lost,
        r.double_applied,
        r.graph_mismatches,
        r.unexpected_errors.len(),
        show(at(0.5)),
        show(ms.last().copied()),
        if r.standby_equal { "yes" } else { "NO" },
        r.map_nodes,
        r.follow_ms,
    )
}

/// Runs the drill and reports what it found.
pub fn failover_test(args: &FailoverArgs) -> anyhow::Result<FailoverReport> {
    anyhow::ensure!(args.min_ms <= args.max_ms, "--min-ms is above --max-ms");
    anyhow::ensure!(
        (1..=args.drill.robots).contains(&args.maps),
        "--maps: 1 to --robots ({})",
        args.drill.robots
    );
    anyhow::ensure!(
        args.db.starts_with("postgres://") || args.db.starts_with("postgresql://"),
        "--db: a postgres:// URL (instances share a PostgreSQL database)"
    );
    let bin = args.drill.server_bin()?;
    let dir = tempfile::tempdir()?;
    let config = dir.path().join("server.toml");
    std::fs::write(&config, format!("lease_ms = {}\n", args.lease_ms))
        .with_context(|| format!("writing {}", config.display()))?;
    let instance = |name: &str| -> anyhow::Result<ServerProcess> {
        Ok(ServerProcess {
            bin: bin.clone(),
            db: PathBuf::from(&args.db),
            config: config.clone(),
            log: dir.path().join(format!("server-{name}.log")),
            http: free_port()?,
            grpc: free_port()?,
        })
    };
    let servers = [instance("a")?, instance("b")?];
    let work = Arc::new(args.drill.workload()?);
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()?;
    let bar = crate::robot::bar(args.kills, "writer kills")?;
    let started = Instant::now();
    let result = runtime.block_on(drill(args, &servers, work, &bar));
    bar.finish_and_clear();
    let mut report = result.map_err(|e| {
        let logs: String = servers
            .iter()
            .map(|s| std::fs::read_to_string(&s.log).unwrap_or_default())
            .collect();
        e.context(format!("the servers' logs:\n{logs}"))
    })?;
    report.seconds = started.elapsed().as_secs_f64();
    if !report.passed() {
        // What the servers said is what explains a failure: kept.
        let kept = dir.keep();
        eprintln!("the servers' logs are kept in {}", kept.display());
    }
    Ok(report)
}

/// What the robots know, shared by their tasks.
struct Acks {
    /// Per robot: the highest seq answered 2xx (or found stored).
    last: Vec<AtomicU64>,
    /// Deltas answered 2xx, over the whole drill.
    answered: AtomicU64,
    /// Per map: the instance that answered its latest delta.
    writer: Vec<AtomicUsize>,
    /// Per map: deltas each instance answered.
    by: Vec<[AtomicU64; 2]>,
}

/// The two server processes; killed if the drill ends early (an error),
/// so that none outlives it.
struct Instances([Option<Child>; 2]);

impl Drop for Instances {
    fn drop(&mut self) {
        for mut child in self.0.iter_mut().filter_map(Option::take) {
            let _ = child.kill();
            let _ = child.wait();
        }
    }
}

/// Per instance, a client of each map.
type Clients = [Vec<Client>; 2];

async fn drill(
    args: &FailoverArgs,
    servers: &[ServerProcess; 2],
    work: Arc<Workload>,
    bar: &indicatif::ProgressBar,
) -> anyhow::Result<FailoverReport> {
    let maps = args.maps;
    let of = |i: usize| -> Vec<Client> {
        (0..maps)
            .map(|m| Client::new(servers[i].url()).in_map(&map_name(m)))
            .collect()
    };
    let clients: Arc<Clients> = Arc::new([of(0), of(1)]);
    let mut children = Instances([None, None]);
    // The first to start takes every map's lease (the maps are made
    // there); the second opens them all and follows.
    for i in 0..2 {
        let mut child = servers[i].spawn()?;
        servers[i].ready(&mut child, &clients[i][0]).await?;
        if i == 0 {
            for m in 1..maps {
                clients[0][0]
                    .create_map(&map_name(m), &Default::default())
                    .await
                    .with_context(|| format!("making map {}", map_name(m)))?;
            }
        }
        children.0[i] = Some(child);
    }
    let acks = Arc::new(Acks {
        last: (0..args.drill.robots).map(|_| AtomicU64::new(0)).collect(),
        answered: AtomicU64::new(0),
        writer: (0..maps).map(|_| AtomicUsize::new(0)).collect(),
        by: (0..maps)
            .map(|_| [AtomicU64::new(0), AtomicU64::new(0)])
            .collect(),
    });
    let mut rng = ChaCha8Rng::seed_from_u64(args.drill.seed);
    let mut report = FailoverReport::default();
    let up = Arc::new(AtomicBool::new(true));
    let errors = Arc::new(std::sync::Mutex::new(Vec::new()));
    let tasks: Vec<_> = (0..args.drill.robots)
        .map(|r| {
            let (clients, work, acks, up, errors) = (
                clients.clone(),
                work.clone(),
                acks.clone(),
                up.clone(),
                errors.clone(),
            );
            tokio::spawn(async move {
                if let Some(e) = stream(&clients, &work.robots[r], r, r % maps, &acks, &up).await
                    && let Ok(mut errors) = errors.lock()
                {
                    errors.push(e);
                }
            })
        })
        .collect();
    while report.kills < args.kills && up.load(Ordering::SeqCst) {
        tokio::time::sleep(Duration::from_millis(
            rng.random_range(args.min_ms..=args.max_ms),
        ))
        .await;
        // The writer of the next map in turn.
        let m = report.kills % maps;
        let w = acks.writer[m].load(Ordering::SeqCst);
        let other = 1 - w;
        let before = acks.by[m][other].load(Ordering::SeqCst);
        let mut child = children.0[w].take().context("the writer is not running")?;
        child.kill().context("SIGKILL")?;
        child.wait()?;
        let killed = Instant::now();
        report.kills += 1;
        bar.inc(1);
        // Until the other instance took a delta of that map (or its robots
        // are done).
        while acks.by[m][other].load(Ordering::SeqCst) == before && !all_sent(&work, &acks, m, maps)
        {
            if killed.elapsed() > Duration::from_secs(60) {
                bail!("no instance took a delta within 60 s of killing the writer");
            }
            tokio::time::sleep(Duration::from_millis(5)).await;
        }
        if acks.by[m][other].load(Ordering::SeqCst) > before {
            report
                .failover_ms
                .push(killed.elapsed().as_secs_f64() * 1e3);
        }
        // The killed instance comes back, a standby now.
        let mut child = servers[w].spawn()?;
        servers[w].ready(&mut child, &clients[w][0]).await?;
        children.0[w] = Some(child);
        check(&clients[other], &work, &acks, &mut report).await?;
        bar.set_message(format!(
            "{} acknowledged, {} lost",
            acks.answered.load(Ordering::SeqCst),
            report.lost
        ));
        if (0..maps).all(|m| all_sent(&work, &acks, m, maps)) {
            break;
        }
    }
    up.store(false, Ordering::SeqCst);
    for t in tasks {
        t.await?;
    }
    report
        .unexpected_errors
        .extend(errors.lock().map(|e| e.clone()).unwrap_or_default());
    check(&clients[0], &work, &acks, &mut report).await?;
    report.maps = maps;
    report.standby_equal = true;
    for m in 0..maps {
        finish(&clients, m, &work, &acks, &mut report).await?;
    }
    for mut child in children.0.iter_mut().filter_map(Option::take) {
        stop_gracefully(&mut child)?;
    }
    Ok(report)
}

// Whether every robot of map `m` (of `maps`) has had all its deltas taken.
fn all_sent(work: &Workload, acks: &Acks, m: usize, maps: usize) -> bool {
    work.robots
        .iter()
        .zip(&acks.last)
        .enumerate()
        .filter(|(r, _)| r % maps == m)
        .all(|(_, (r, last))| last.load(Ordering::SeqCst) as usize >= r.bodies.len())
}

// Sends robot `r`'s deltas into map `m`, each until one instance takes it,
// until they are all in or `up` is cleared; an error that is not the
// failover's own.
async fn stream(
    clients: &Clients,
    robot: &RobotStream,
    r: usize,
    m: usize,
    acks: &Acks,
    up: &AtomicBool,
) -> Option<String> {
    let mut at = acks.writer[m].load(Ordering::SeqCst);
    let first = acks.last[r].load(Ordering::SeqCst) + 1;
    for seq in first..=robot.bodies.len() as u64 {
        let body = &robot.bodies[seq as usize - 1];
        loop {
            if !up.load(Ordering::SeqCst) {
                return None;
            }
            match clients[at][m]
                .push_protobuf(robot.robot.as_str(), body.clone())
                .await
            {
                Ok(receipt) if receipt.version == seq => {
                    acks.last[r].store(seq, Ordering::SeqCst);
                    acks.answered.fetch_add(1, Ordering::SeqCst);
                    acks.by[m][at].fetch_add(1, Ordering::SeqCst);
                    acks.writer[m].store(at, Ordering::SeqCst);
                    break;
                }
                Ok(receipt) => {
                    return Some(format!(
                        "{} seq {seq}: answered version {}",
                        robot.robot, receipt.version
                    ));
                }
                // Over the robot's rate: wait, and send it again.
                Err(ClientError::Api { status: 429, .. }) => {
                    tokio::time::sleep(Duration::from_millis(100)).await;
                }
                // A standby (it names the writer): the other instance.
                Err(ClientError::Api {
                    status: 503, body, ..
                }) if body.error.code == "not_writer" => {
                    at = 1 - at;
                    tokio::time::sleep(Duration::from_millis(20)).await;
                }
                // Passing (in flight, a failed batch): here again.
                Err(ClientError::Api { status: 503, .. }) => {
                    tokio::time::sleep(Duration::from_millis(50)).await;
                }
                // Killed (refused, or cut mid-request): the other instance.
                Err(ClientError::Transport(_)) => {
                    at = 1 - at;
                    tokio::time::sleep(Duration::from_millis(20)).await;
                }
                Err(e) => return Some(format!("{} seq {seq}: {e}", robot.robot)),
            }
        }
    }
    None
}

// On an instance (either reads what is stored): each robot's graph, at its
// latest stored version in its map, is its deltas 1..version applied in
// order.
async fn check(
    clients: &[Client],
    work: &Workload,
    acks: &Acks,
    report: &mut FailoverReport,
) -> anyhow::Result<()> {
    report.acknowledged = acks.answered.load(Ordering::SeqCst);
    for (r, stream) in work.robots.iter().enumerate() {
        let client = &clients[r % clients.len()];
        let view = match client.robot_graph(stream.robot.as_str(), None).await {
            Ok(v) => v,
            // None stored yet.
            Err(ClientError::Api { status: 404, .. }) => continue,
            Err(e) => return Err(e.into()),
        };
        if view.version == 0 {
            continue;
        }
        if let Err(why) = same_graph(&view, &stream.deltas[..view.version as usize]) {
            report.graph_mismatches += 1;
            report
                .unexpected_errors
                .push(format!("{} v{}: {why}", stream.robot, view.version));
        }
    }
    Ok(())
}

// At the end, robots stopped, for map `m`: nothing acknowledged is
// missing, nothing is stored twice, and the standby follows to the
// writer's very map.
async fn finish(
    clients: &Clients,
    m: usize,
    work: &Workload,
    acks: &Acks,
    report: &mut FailoverReport,
) -> anyhow::Result<()> {
    let maps = clients[0].len();
    let w = acks.writer[m].load(Ordering::SeqCst);
    let (writer, standby) = (&clients[w][m], &clients[1 - w][m]);
    let list = writer.robots().await?;
    let history = writer.map_history().await?;
    report.acknowledged = acks.answered.load(Ordering::SeqCst);
    let ours = work
        .robots
        .iter()
        .enumerate()
        .filter(|(r, _)| r % maps == m);
    for (r, stream) in ours {
        let version = list
            .robots
            .iter()
            .find(|s| s.robot == stream.robot.as_str())
            .map_or(0, |s| s.version);
        report.lost += acks.last[r].load(Ordering::SeqCst).saturating_sub(version);
        let rows = history
            .changes
            .iter()
            .filter(|c| c.robot == stream.robot.as_str())
            .count() as u64;
        report.double_applied += rows.saturating_sub(version);
    }
    let mut seen = std::collections::BTreeSet::new();
    for c in &history.changes {
        if !seen.insert((c.robot.clone(), c.seq)) {
            report.double_applied += 1;
        }
    }
    // A robot of another map in this map's history is stored in the wrong
    // place: count it as stored twice.
    report.double_applied += history
        .changes
        .iter()
        .filter(|c| {
            !work
                .robots
                .iter()
                .enumerate()
                .any(|(r, s)| r % maps == m && s.robot.as_str() == c.robot)
        })
        .count() as u64;
    let live = writer.map(true).await?;
    report.map_nodes += live.nodes.len();
    let started = Instant::now();
    let mut equal = false;
    while started.elapsed() < Duration::from_secs(30) {
        if standby.map(true).await? == live {
            equal = true;
            break;
        }
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    report.standby_equal &= equal;
    report.follow_ms = report.follow_ms.max(started.elapsed().as_secs_f64() * 1e3);
    Ok(())
}
