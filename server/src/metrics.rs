//! [`ServiceMetrics`]: what `/metrics` reports, in the Prometheus text
//! format. One registry per service (no global state), so tests run many.

use std::time::Duration;

use cograph_core::merge::AlignmentDecision;
use prometheus_client::encoding::text::encode;
use prometheus_client::metrics::counter::Counter;
use prometheus_client::metrics::family::Family;
use prometheus_client::metrics::gauge::Gauge;
use prometheus_client::metrics::histogram::{Histogram, exponential_buckets};
use prometheus_client::registry::Registry;

type Labels = Vec<(String, String)>;

fn labels(key: &str, value: &str) -> Labels {
    vec![(key.to_owned(), value.to_owned())]
}

fn latency() -> Histogram {
    // 0.1 ms to about 1.6 s.
    Histogram::new(exponential_buckets(0.0001, 2.0, 15))
}

/// The service's counters, gauges and latency histograms.
#[derive(Debug)]
pub struct ServiceMetrics {
    registry: Registry,
    accepted: Family<Labels, Counter>,
    rejected: Family<Labels, Counter>,
    bytes: Family<Labels, Counter>,
    nodes: Family<Labels, Counter>,
    alignments: Family<Labels, Counter>,
    queries: Family<Labels, Counter>,
    ingest_seconds: Histogram,
    query_seconds: Histogram,
    commit_deltas: Histogram,
    global_nodes: Gauge,
    robots: Family<Labels, Gauge>,
    ann_nodes: Gauge,
    ann_lists: Gauge,
    ann_queries: Counter,
    disk_full: Gauge,
}

impl Default for ServiceMetrics {
    fn default() -> Self {
        let mut registry = Registry::with_prefix("cograph");
        let m = Self {
            accepted: Family::default(),
            rejected: Family::default(),
            bytes: Family::default(),
            nodes: Family::default(),
            alignments: Family::default(),
            queries: Family::default(),
            ingest_seconds: latency(),
            query_seconds: latency(),
            // Powers of two from 1 to the most one transaction holds.
            commit_deltas: Histogram::new(exponential_buckets(
                1.0,
                2.0,
                crate::service::MAX_COMMIT.ilog2() as u16 + 1,
            )),
            global_nodes: Gauge::default(),
            robots: Family::default(),
            ann_nodes: Gauge::default(),
            ann_lists: Gauge::default(),
            ann_queries: Counter::default(),
            disk_full: Gauge::default(),
            registry: Registry::default(),
        };
        registry.register(
            "deltas_accepted",
            "Deltas accepted, by robot",
            m.accepted.clone(),
        );
        registry.register(
            "deltas_rejected",
            "Deltas refused, by reason (the error code)",
            m.rejected.clone(),
        );
        registry.register(
            "bytes_received",
            "Request bytes of accepted deltas, by robot",
            m.bytes.clone(),
        );
        registry.register(
            "nodes_received",
            "Nodes of accepted deltas, by robot and by the feature tier they came at (raw: uncoded)",
            m.nodes.clone(),
        );
        registry.register(
            "alignment_decisions",
            "Alignment decisions, by kind (anchor, recognized, joined, realigned, withdrawn)",
            m.alignments.clone(),
        );
        registry.register("queries", "Queries, by kind and outcome", m.queries.clone());
        registry.register(
            "ingest_seconds",
            "Time to take in one delta (parse, decode, merge, commit)",
            m.ingest_seconds.clone(),
        );
        registry.register(
            "query_seconds",
            "Time to answer one query",
            m.query_seconds.clone(),
        );
        registry.register(
            "commit_deltas",
            "Deltas stored per transaction (group commit: the batches that waited for the one before)",
            m.commit_deltas.clone(),
        );
        registry.register(
            "global_nodes",
            "Nodes of the global map",
            m.global_nodes.clone(),
        );
        registry.register("robots", "Robots, by alignment state", m.robots.clone());
        registry.register(
            "ann_nodes",
            "Nodes the ANN index holds (as of its last follow)",
            m.ann_nodes.clone(),
        );
        registry.register(
            "ann_lists",
            "Lists (k-means centroids) of the ANN index, as last trained",
            m.ann_lists.clone(),
        );
        registry.register(
            "ann_queries",
            "Queries ranked over the ANN index's candidates instead of every row",
            m.ann_queries.clone(),
        );
        registry.register(
            "disk_full",
            "1 while deltas are refused because the disk that holds the database is full",
            m.disk_full.clone(),
        );
        Self { registry, ..m }
    }
}

impl ServiceMetrics {
    /// One transaction of the writer's stored, holding `deltas` deltas.
    pub fn committed(&self, deltas: usize) {
        self.commit_deltas.observe(deltas as f64);
    }

    /// One delta taken in from `robot`.
    pub fn accepted(&self, robot: &str, bytes: usize, took: Duration) {
        self.accepted.get_or_create(&labels("robot", robot)).inc();
        self.bytes
            .get_or_create(&labels("robot", robot))
            .inc_by(bytes as u64);
        self.ingest_seconds.observe(took.as_secs_f64());
    }

    /// `n` nodes of an accepted delta from `robot` came at `tier`.
    pub fn nodes_received(&self, robot: &str, tier: &str, n: u64) {
        let l = vec![
            ("robot".to_owned(), robot.to_owned()),
            ("tier".to_owned(), tier.to_owned()),
        ];
        self.nodes.get_or_create(&l).inc_by(n);
    }

    /// One delta refused, for `reason`.
    pub fn rejected(&self, reason: &str) {
        self.rejected.get_or_create(&labels("reason", reason)).inc();
    }

    /// Alignment decisions taken.
    pub fn decided(&self, decisions: &[AlignmentDecision]) {
        for d in decisions {
            self.alignments
                .get_or_create(&labels("kind", d.kind.as_str()))
                .inc();
        }
    }

    /// One query answered (or refused, `outcome` = the error code).
    pub fn queried(&self, kind: &str, outcome: &str, took: Duration) {
        self.queries
            .get_or_create(&vec![
                ("kind".to_owned(), kind.to_owned()),
                ("outcome".to_owned(), outcome.to_owned()),
            ])
            .inc();
        self.query_seconds.observe(took.as_secs_f64());
    }

    /// The ANN index caught up: `live` nodes in `lists` lists.
    pub fn ann_followed(&self, live: usize, lists: usize) {
        self.ann_nodes.set(live as i64);
        self.ann_lists.set(lists as i64);
    }

    /// Deltas are refused for a full disk (`true`), or taken again.
    pub fn disk_full(&self, full: bool) {
        self.disk_full.set(i64::from(full));
    }

    /// One query ranked over the ANN index's candidates.
    pub fn ann_queried(&self) {
        self.ann_queries.inc();
    }

    /// The text exposition, with the gauges set to `global_nodes` and the
    /// robots `(aligned, pending)`.
    pub fn render(&self, global_nodes: usize, robots: (usize, usize)) -> String {
        self.global_nodes.set(global_nodes as i64);
        self.robots
            .get_or_create(&labels("state", "aligned"))
            .set(robots.0 as i64);
        self.robots
            .get_or_create(&labels("state", "pending"))
            .set(robots.1 as i64);
        let mut out = String::new();
        // Writing into a String cannot fail.
        encode(&mut out, &self.registry).expect("metrics encode");
        out
    }
}
