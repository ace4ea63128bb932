//! [`LocalServer`]: the real map service in this process, on a loopback port
//! and a fresh database in a temporary folder, for the commands that need a
//! server of their own (`sim eval`, `load`).

use anyhow::Context;
use cograph_client::Client;
use cograph_server::ServiceConfig;

/// A running in-process server; [`LocalServer::stop`] shuts it down cleanly.
pub struct LocalServer {
    /// A client of it.
    pub client: Client,
    stop: tokio::sync::oneshot::Sender<()>,
    task: tokio::task::JoinHandle<Result<(), cograph_server::RunError>>,
    // Removed when the server is dropped.
    _dir: tempfile::TempDir,
}

impl LocalServer {
    /// Starts one with `config` (inside a tokio runtime).
    pub async fn start(config: ServiceConfig) -> anyhow::Result<Self> {
        let dir = tempfile::tempdir().context("a temporary folder for the database")?;
        let service = cograph_server::open(&dir.path().join("cograph.db"), config).await?;
        let http = tokio::net::TcpListener::bind("127.0.0.1:0").await?;
        let grpc = tokio::net::TcpListener::bind("127.0.0.1:0").await?;
        let client = Client::new(format!("http://{}", http.local_addr()?));
        let (stop, stopped) = tokio::sync::oneshot::channel::<()>();
        let task = tokio::spawn(cograph_server::run(service, http, grpc, async {
            let _ = stopped.await;
        }));
        Ok(Self {
            client,
            stop,
            task,
            _dir: dir,
        })
    }

    /// Stops accepting, finishes what is in flight, closes the database.
    pub async fn stop(self) -> anyhow::Result<()> {
        let _ = self.stop.send(());
        self.task.await.context("the server task")??;
        Ok(())
    }
}
