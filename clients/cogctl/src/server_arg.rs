//! `--server` and `--token`: where the service is, for every command that
//! talks to it (the robot's `agent` too).

use anyhow::Context;
use clap::Args;
use cograph_client::Client;

/// Where the service is.
#[derive(Args, Debug, Clone)]
pub struct ServerArg {
    /// The service's REST address.
    #[arg(long, env = "COGRAPH_URL", default_value = "http://127.0.0.1:8080")]
    pub server: String,
    /// Access token, when the service checks them (`cogctl token create`).
    #[arg(long, env = "COGRAPH_TOKEN", hide_env_values = true)]
    pub token: Option<String>,
}

impl ServerArg {
    /// A client of the service, sending the token.
    pub fn client(&self) -> anyhow::Result<Client> {
        Client::with_token(&self.server, self.token.as_deref()).context("--token")
    }
}
