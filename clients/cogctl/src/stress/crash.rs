//! `cogctl crash-test`: robots stream deltas into the real server binary,
//! which is killed with SIGKILL at random moments and restarted on the same
//! database, again and again. After every kill it checks that every delta
//! answered 2xx is still there, that each robot's stored graph is exactly
//! its deltas 1..version applied in order (never half a delta), and that
//! `PRAGMA integrity_check` is ok; at the end, that the live global map
//! equals the one a restart rebuilds from the stored graphs and decisions,
//! from the snapshot saved at shutdown and from every delta. The server
//! saves snapshots often (`--snapshot-every`), so restarts load ones that
//! were stored with the delta before a kill.

use std::path::{Path, PathBuf};
use std::process::{Child, Command};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::time::{Duration, Instant};

use anyhow::{Context, bail};
use clap::Args;
use cograph_client::{Client, ClientError};
use cograph_core::graph::CoGraph;
use cograph_core::wire::api::RobotGraphView;
use cograph_server::store::Store;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::Serialize;

use super::workload::{RobotStream, workload};

/// What every kill drill takes: its team's streams, the seed, the server
/// binary and where the report goes (flattened into each drill's options).
#[derive(Args, Debug)]
pub struct DrillArgs {
    /// Robots streaming at once.
    #[arg(long, default_value_t = 3)]
    pub robots: usize,
    /// Deltas each robot has (the kills stop early when all are in).
    #[arg(long, default_value_t = 3000)]
    pub deltas: usize,
    /// Nodes per delta.
    #[arg(long, default_value_t = 8)]
    pub nodes: usize,
    /// Seed of the house, the streams and the kill times.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// The server binary (default: `cograph-server` beside this `cogctl`).
    #[arg(long)]
    pub server_bin: Option<PathBuf>,
    /// Also write the report as JSON here.
    #[arg(long)]
    pub json: Option<PathBuf>,
}

impl DrillArgs {
    /// The team's streams.
    pub(super) fn workload(&self) -> anyhow::Result<super::workload::Workload> {
        workload(self.robots, self.deltas, self.nodes, self.seed)
    }

    /// The server binary to run.
    pub(super) fn server_bin(&self) -> anyhow::Result<PathBuf> {
        match &self.server_bin {
            Some(b) => Ok(b.clone()),
            None => sibling_server_bin(),
        }
    }

    /// Prints `text`, writes `report` to `--json`, and fails unless it
    /// `passed` (the drill `what`).
    pub(super) fn conclude<R: Serialize>(
        &self,
        text: &str,
        report: &R,
        passed: bool,
        what: &str,
    ) -> anyhow::Result<()> {
        println!("{text}");
        if let Some(path) = &self.json {
            std::fs::write(path, serde_json::to_vec_pretty(report)?)
                .with_context(|| format!("writing {}", path.display()))?;
        }
        if !passed {
            bail!("the {what} failed: {}", serde_json::to_string(report)?);
        }
        Ok(())
    }
}

/// Options of `cogctl crash-test`.
#[derive(Args, Debug)]
pub struct CrashArgs {
    /// How many times to kill the server.
    #[arg(long, default_value_t = 100)]
    pub kills: usize,
    #[command(flatten)]
    pub drill: DrillArgs,
    /// A kill comes this many milliseconds after the robots resume, at least...
    #[arg(long, default_value_t = 20)]
    pub min_ms: u64,
    /// ...and at most.
    #[arg(long, default_value_t = 400)]
    pub max_ms: u64,
    /// The server saves its map every this many deltas (its
    /// `snapshot_every`, with `snapshot_min_ms = 0`), so that restarts load
    /// snapshots the kills may have caught half-written; 0: no snapshots,
    /// every restart replays all.
    #[arg(long, default_value_t = 25)]
    pub snapshot_every: usize,
    /// Keep the database and the server's logs in this folder (default: a
    /// temporary folder, removed afterwards).
    #[arg(long)]
    pub keep: Option<PathBuf>,
}

/// What a crash test found.
#[derive(Debug, Default, Serialize)]
pub struct CrashReport {
    /// SIGKILLs delivered.
    pub kills: usize,
    /// Deltas answered 2xx.
    pub acknowledged: u64,
    /// Acknowledged deltas missing after a restart (the goal is 0).
    pub lost: u64,
    /// Deltas stored whose answer never arrived (allowed).
    pub stored_unanswered: u64,
    /// Restarts at which a robot's stored graph was not its deltas applied in order.
    pub graph_mismatches: usize,
    /// `PRAGMA integrity_check` answers other than ok.
    pub integrity_failures: usize,
    /// Errors while the server was up (before the kill).
    pub unexpected_errors: Vec<String>,
    /// Whether the live global map equalled the rebuilt one at the end (from
    /// the snapshot saved at shutdown, and from every delta).
    pub map_rebuilt_equal: bool,
    /// Nodes of that map.
    pub map_nodes: usize,
    /// Wall time, seconds.
    pub seconds: f64,
}

impl CrashReport {
    /// Whether every guarantee held.
    pub fn passed(&self) -> bool {
        self.lost == 0
            && self.graph_mismatches == 0
            && self.integrity_failures == 0
            && self.unexpected_errors.is_empty()
            && self.map_rebuilt_equal
    }
}

/// The `cograph-server` binary next to the running executable.
pub fn sibling_server_bin() -> anyhow::Result<PathBuf> {
    let me = std::env::current_exe().context("locating cogctl")?;
    let bin = me.with_file_name(format!("cograph-server{}", std::env::consts::EXE_SUFFIX));
    if !bin.is_file() {
        bail!(
            "{} is missing: build it (cargo build -p cograph-server) or pass --server-bin",
            bin.display()
        );
    }
    Ok(bin)
}

/// A free loopback port (bound, then released for the server to take).
pub fn free_port() -> anyhow::Result<u16> {
    Ok(std::net::TcpListener::bind("127.0.0.1:0")?
        .local_addr()?
        .port())
}

/// The server binary on a database (a file, or a PostgreSQL URL) and two
/// loopback ports.
pub(super) struct ServerProcess {
    pub(super) bin: PathBuf,
    pub(super) db: PathBuf,
    // Its configuration file.
    pub(super) config: PathBuf,
    pub(super) log: PathBuf,
    pub(super) http: u16,
    pub(super) grpc: u16,
}

impl ServerProcess {
    pub(super) fn url(&self) -> String {
        format!("http://127.0.0.1:{}", self.http)
    }

    pub(super) fn spawn(&self) -> anyhow::Result<Child> {
        let log = std::fs::OpenOptions::new()
            .create(true)
            .append(true)
            .open(&self.log)?;
        Command::new(&self.bin)
            .arg("--db")
            .arg(&self.db)
            .arg("--config")
            .arg(&self.config)
            .args(["--http", &format!("127.0.0.1:{}", self.http)])
            .args(["--grpc", &format!("127.0.0.1:{}", self.grpc)])
            .arg("--no-text-model")
            // Warnings unless asked for more (a failed drill's logs).
            .env(
                "RUST_LOG",
                std::env::var("COGRAPH_DRILL_LOG").unwrap_or_else(|_| "warn".into()),
            )
            // The server logs to stdout; both go to its log.
            .stdout(log.try_clone()?)
            .stderr(log)
            .spawn()
            .with_context(|| format!("starting {}", self.bin.display()))
    }

    // Waits until the server answers, or fails with its log when it died.
    pub(super) async fn ready(&self, child: &mut Child, client: &Client) -> anyhow::Result<()> {
        let started = Instant::now();
        loop {
            if client.robots().await.is_ok() {
                return Ok(());
            }
            if let Some(status) = child.try_wait()? {
                let log = std::fs::read_to_string(&self.log).unwrap_or_default();
                bail!("the server exited ({status}) on restart:\n{log}");
            }
            if started.elapsed() > Duration::from_secs(120) {
                bail!("the server did not answer within 120 s");
            }
            tokio::time::sleep(Duration::from_millis(20)).await;
        }
    }
}

/// Runs `cogctl crash-test`.
pub fn run(args: CrashArgs) -> anyhow::Result<()> {
    let report = crash_test(&args)?;
    args.drill.conclude(
        &render(&args, &report),
        &report,
        report.passed(),
        "crash test",
    )
}

fn render(args: &CrashArgs, r: &CrashReport) -> String {
    format!(
        "{} kills of {} robots streaming {}-node deltas, {:.1} s\n\
         acknowledged deltas: {}; lost after a restart: {}; stored but unanswered: {}\n\
         graphs not equal to their deltas applied in order: {}; integrity_check failures: {}\n\
         errors while the server was up: {}\n\
         global map after a rebuild equals the live one: {} ({} nodes)",
        r.kills,
        args.drill.robots,
        args.drill.nodes,
        r.seconds,
        r.acknowledged,
        r.lost,
        r.stored_unanswered,
        r.graph_mismatches,
        r.integrity_failures,
        r.unexpected_errors.len(),
        if r.map_rebuilt_equal { "yes" } else { "NO" },
        r.map_nodes
    )
}

/// Runs the drill and reports what it found.
pub fn crash_test(args: &CrashArgs) -> anyhow::Result<CrashReport> {
    anyhow::ensure!(args.min_ms <= args.max_ms, "--min-ms is above --max-ms");
    let bin = args.drill.server_bin()?;
    let tmp = tempfile::tempdir()?;
    let dir = match &args.keep {
        Some(d) => {
            std::fs::create_dir_all(d)?;
            d.clone()
        }
        None => tmp.path().to_owned(),
    };
    let config = dir.join("server.toml");
    std::fs::write(
        &config,
        format!(
            "snapshot_every = {}\nsnapshot_min_ms = 0\n",
            args.snapshot_every
        ),
    )
    .with_context(|| format!("writing {}", config.display()))?;
    let server = ServerProcess {
        bin,
        db: dir.join("crash.db"),
        config,
        log: dir.join("server.log"),
        http: free_port()?,
        grpc: free_port()?,
    };
    let work = Arc::new(args.drill.workload()?);
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()?;
    let bar = crate::robot::bar(args.kills, "kills")?;
    let started = Instant::now();
    let mut report = runtime.block_on(drill(args, &server, work, &bar))?;
    bar.finish_and_clear();
    report.seconds = started.elapsed().as_secs_f64();
    Ok(report)
}

async fn drill(
    args: &CrashArgs,
    server: &ServerProcess,
    work: Arc<super::workload::Workload>,
    bar: &indicatif::ProgressBar,
) -> anyhow::Result<CrashReport> {
    let client = Client::new(server.url());
    let mut rng = ChaCha8Rng::seed_from_u64(args.drill.seed);
    let acked = Arc::new(Acks {
        last: (0..args.drill.robots).map(|_| AtomicU64::new(0)).collect(),
        answered: AtomicU64::new(0),
    });
    let mut report = CrashReport::default();
    loop {
        let mut child = server.spawn()?;
        server.ready(&mut child, &client).await?;
        let versions = check_restart(&client, &work, &acked, &mut report).await?;
        let done = versions
            .iter()
            .zip(&work.robots)
            .all(|(v, r)| *v as usize == r.deltas.len());
        if report.kills == args.kills || done {
            return finish(server, child, &client, &work, &acked, &mut report).await;
        }
        // The robots resume where the server is, and the server dies mid-stream.
        let up = Arc::new(AtomicBool::new(true));
        let tasks: Vec<_> = (0..args.drill.robots)
            .map(|r| {
                let (client, work, acked, up) =
                    (client.clone(), work.clone(), acked.clone(), up.clone());
                let from = versions[r] + 1;
                let until = work.robots[r].bodies.len() as u64;
                tokio::spawn(async move {
                    stream(&client, &work.robots[r], from..=until, &acked, r, &up).await
                })
            })
            .collect();
        tokio::time::sleep(Duration::from_millis(
            rng.random_range(args.min_ms..=args.max_ms),
        ))
        .await;
        up.store(false, Ordering::SeqCst);
        child.kill().context("SIGKILL")?;
        child.wait()?;
        report.kills += 1;
        bar.inc(1);
        for t in tasks {
            if let Some(e) = t.await? {
                report.unexpected_errors.push(e);
            }
        }
        integrity(&server.db, &mut report).await?;
        bar.set_message(format!(
            "{} acknowledged, {} lost",
            report.acknowledged, report.lost
        ));
    }
}

/// What the robots know was accepted.
struct Acks {
    /// Per robot: the highest seq the server answered 2xx or holds.
    last: Vec<AtomicU64>,
    /// Deltas answered 2xx, over the whole drill.
    answered: AtomicU64,
}

// Sends robot `r`'s deltas `seqs` until the server stops answering;
// returns an error that came while the server was still up.
async fn stream(
    client: &Client,
    robot: &RobotStream,
    seqs: std::ops::RangeInclusive<u64>,
    acks: &Acks,
    r: usize,
    up: &AtomicBool,
) -> Option<String> {
    for seq in seqs {
        let body = &robot.bodies[seq as usize - 1];
        let mut answer = client
            .push_protobuf(robot.robot.as_str(), body.clone())
            .await;
        // Over the robot's rate: wait as a robot would, and send it again.
        while matches!(answer, Err(ClientError::Api { status: 429, .. })) {
            tokio::time::sleep(Duration::from_millis(100)).await;
            answer = client
                .push_protobuf(robot.robot.as_str(), body.clone())
                .await;
        }
        match answer {
            Ok(receipt) if receipt.version == seq => {
                acks.last[r].store(seq, Ordering::SeqCst);
                acks.answered.fetch_add(1, Ordering::SeqCst);
            }
            Ok(receipt) => {
                return Some(format!(
                    "{} seq {seq}: answered version {}",
                    robot.robot, receipt.version
                ));
            }
            Err(e) if up.load(Ordering::SeqCst) => {
                return Some(format!("{} seq {seq}: {e}", robot.robot));
            }
            Err(_) => return None,
        }
    }
    None
}

// After a restart: every acknowledged delta is there, and each robot's graph
// is its deltas 1..version applied in order. The robots' versions.
async fn check_restart(
    client: &Client,
    work: &super::workload::Workload,
    acks: &Acks,
    report: &mut CrashReport,
) -> anyhow::Result<Vec<u64>> {
    let list = client.robots().await?;
    let mut versions = Vec::with_capacity(work.robots.len());
    report.acknowledged = acks.answered.load(Ordering::SeqCst);
    for (r, stream) in work.robots.iter().enumerate() {
        let version = list
            .robots
            .iter()
            .find(|s| s.robot == stream.robot.as_str())
            .map_or(0, |s| s.version);
        let acknowledged = acks.last[r].load(Ordering::SeqCst);
        report.lost += acknowledged.saturating_sub(version);
        report.stored_unanswered += version.saturating_sub(acknowledged);
        // What is stored from here on counts as answered: the robot resumes after it.
        acks.last[r].store(version.max(acknowledged), Ordering::SeqCst);
        if version > 0 {
            let view = client
                .robot_graph(stream.robot.as_str(), Some(version))
                .await?;
            if let Err(why) = same_graph(&view, &stream.deltas[..version as usize]) {
                report.graph_mismatches += 1;
                report
                    .unexpected_errors
                    .push(format!("{} v{version}: {why}", stream.robot));
            }
        }
        versions.push(version);
    }
    Ok(versions)
}

/// The stored graph against `deltas` applied in order.
pub(super) fn same_graph(
    view: &RobotGraphView,
    deltas: &[cograph_core::graph::GraphDelta],
) -> Result<(), String> {
    let mut g = CoGraph::new(deltas[0].robot.clone());
    for d in deltas {
        g.apply(d)
            .map_err(|e| format!("replaying seq {}: {e}", d.seq))?;
    }
    if view.nodes.len() != g.nodes().len() {
        return Err(format!(
            "{} nodes stored, {} expected",
            view.nodes.len(),
            g.nodes().len()
        ));
    }
    for n in &view.nodes {
        let want = g
            .nodes()
            .get(&n.id)
            .ok_or(format!("node {} should not be there", n.id))?;
        // The wire rounds positions to 0.5 cm.
        let close = n
            .position
            .iter()
            .zip(want.position)
            .all(|(a, b)| (a - b).abs() <= 0.006);
        if n.label != want.label || !close {
            return Err(format!(
                "node {} differs: stored {} at {:?}, its deltas say {} at {:?}",
                n.id, n.label, n.position, want.label, want.position
            ));
        }
    }
    let edges: Vec<[u32; 2]> = g.edges().iter().map(|e| [e.low(), e.high()]).collect();
    if view.edges != edges {
        return Err(format!(
            "{} edges stored, {} expected",
            view.edges.len(),
            edges.len()
        ));
    }
    Ok(())
}

async fn integrity(db: &Path, report: &mut CrashReport) -> anyhow::Result<()> {
    let answer = Store::integrity_check(db).await?;
    if answer != "ok" {
        report.integrity_failures += 1;
        report
            .unexpected_errors
            .push(format!("integrity_check: {answer}"));
    }
    Ok(())
}

// Deltas the last run sends live, per robot, before the live map is read.
const LIVE_AT_END: u64 = 50;

// The last run: more deltas in live, the live map read, a graceful stop,
// a restart (which rebuilds the map from the database), the map read again.
async fn finish(
    server: &ServerProcess,
    mut child: Child,
    client: &Client,
    work: &Arc<super::workload::Workload>,
    acked: &Acks,
    report: &mut CrashReport,
) -> anyhow::Result<CrashReport> {
    let up = AtomicBool::new(true);
    for (r, robot) in work.robots.iter().enumerate() {
        let from = acked.last[r].load(Ordering::SeqCst) + 1;
        let until = (from + LIVE_AT_END - 1).min(robot.bodies.len() as u64);
        if let Some(e) = stream(client, robot, from..=until, acked, r, &up).await {
            report.unexpected_errors.push(e);
        }
    }
    let live = client.map(false).await?;
    stop_gracefully(&mut child)?;
    integrity(&server.db, report).await?;
    let mut child = server.spawn()?;
    server.ready(&mut child, client).await?;
    check_restart(client, work, acked, report).await?;
    let rebuilt = client.map(false).await?;
    stop_gracefully(&mut child)?;
    // And from every delta, no snapshot: the same map again.
    std::fs::write(&server.config, "snapshot_every = 0\n")?;
    let mut child = server.spawn()?;
    server.ready(&mut child, client).await?;
    let replayed = client.map(false).await?;
    report.map_rebuilt_equal = live == rebuilt && live == replayed;
    report.map_nodes = rebuilt.nodes.len();
    stop_gracefully(&mut child)?;
    integrity(&server.db, report).await?;
    Ok(std::mem::take(report))
}

/// SIGTERM, then wait: the server finishes what is in flight and closes the database.
pub(super) fn stop_gracefully(child: &mut Child) -> anyhow::Result<()> {
    let status = Command::new("kill")
        .args(["-TERM", &child.id().to_string()])
        .status()
        .context("running kill -TERM")?;
    anyhow::ensure!(status.success(), "kill -TERM failed");
    let status = child.wait()?;
    anyhow::ensure!(
        status.success(),
        "the server exited with {status} on SIGTERM"
    );
    Ok(())
}
