//! Shared helpers of the end-to-end tests (`tests/e2e/`): a real server on
//! port 0 over a SQLite file, the shipped table, and generated scenes.

use std::path::{Path, PathBuf};

use cograph_client::{Client, GrpcClient};
use cograph_core::codec::{CompressionPolicy, Compressor};
use cograph_core::graph::GraphDelta;
use cograph_core::scenario::{Scene, SceneConfig};
use cograph_core::shipped;
use cograph_core::table::EmbeddingTable;
use cograph_core::wire::encode_delta;
use cograph_server::ServiceConfig;
use tokio::sync::oneshot;
use tokio::task::JoinHandle;

/// The shipped embedding table.
pub fn table() -> EmbeddingTable {
    shipped::table()
}

/// A two-robot scene of the default shape.
pub fn scene(table: &EmbeddingTable, seed: u64) -> Scene {
    Scene::generate(
        table,
        &SceneConfig {
            seed,
            ..SceneConfig::default()
        },
    )
}

/// `delta` coded with the default codec (validated as `cogctl encode` does)
/// and encoded as protobuf.
pub fn coded_protobuf(delta: &GraphDelta) -> Vec<u8> {
    let codec = shipped::codec(shipped::DEFAULT_CODEC)
        .expect("default codec shipped")
        .expect("loads");
    let mut d = delta.clone();
    Compressor::new(&codec, CompressionPolicy::default())
        .compress(&mut d)
        .expect("compresses");
    encode_delta(&d, &shipped::vocabulary()).expect("encodes")
}

/// A server running in this process on ports chosen by the OS.
pub struct TestServer {
    /// REST client.
    pub client: Client,
    /// gRPC address.
    pub grpc_url: String,
    /// The database file.
    pub db: PathBuf,
    stop: Option<oneshot::Sender<()>>,
    task: Option<JoinHandle<()>>,
}

impl TestServer {
    /// Starts a server over `db` with `config`.
    pub async fn start(db: &Path, config: ServiceConfig) -> Self {
        let service = cograph_server::open(db, config)
            .await
            .expect("server opens");
        let http = tokio::net::TcpListener::bind("127.0.0.1:0")
            .await
            .expect("bind");
        let grpc = tokio::net::TcpListener::bind("127.0.0.1:0")
            .await
            .expect("bind");
        let base = format!("http://{}", http.local_addr().expect("addr"));
        let grpc_url = format!("http://{}", grpc.local_addr().expect("addr"));
        let (tx, rx) = oneshot::channel::<()>();
        let task = tokio::spawn(async move {
            cograph_server::run(service, http, grpc, async {
                let _ = rx.await;
            })
            .await
            .expect("server runs");
        });
        Self {
            client: Client::new(base),
            grpc_url,
            db: db.to_owned(),
            stop: Some(tx),
            task: Some(task),
        }
    }

    /// A gRPC client of this server.
    pub async fn grpc(&self) -> GrpcClient {
        GrpcClient::connect(self.grpc_url.clone())
            .await
            .expect("grpc connects")
    }

    /// Shuts the server down and waits until the database is closed.
    pub async fn stop(mut self) {
        if let Some(tx) = self.stop.take() {
            let _ = tx.send(());
        }
        if let Some(t) = self.task.take() {
            t.await.expect("server task ends cleanly");
        }
    }
}
