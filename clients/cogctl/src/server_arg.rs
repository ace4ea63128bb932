//! `--server`, `--token` and `--map`: where the service is and which of its
//! maps, for every command that talks to it (the robot's `agent` too).

use anyhow::Context;
use clap::Args;
use cograph_client::Client;
use cograph_core::wire::MapName;

/// Where the service is.
#[derive(Args, Debug, Clone)]
pub struct ServerArg {
    /// The service's REST address.
    #[arg(long, env = "COGRAPH_URL", default_value = "http://127.0.0.1:8080")]
    pub server: String,
    /// Access token, when the service checks them (`cogctl token create`).
    #[arg(long, env = "COGRAPH_TOKEN", hide_env_values = true)]
    pub token: Option<String>,
    /// The map (one deployment serves many: `cogctl maps list`); `default`
    /// is the map of the routes without one.
    #[arg(long, env = "COGRAPH_MAP", default_value = MapName::DEFAULT, value_parser = map_name)]
    pub map: MapName,
}

fn map_name(s: &str) -> Result<MapName, String> {
    MapName::new(s)
}

impl ServerArg {
    /// A client of the service's map, sending the token.
    pub fn client(&self) -> anyhow::Result<Client> {
        Ok(Client::with_token(&self.server, self.token.as_deref())
            .context("--token")?
            .in_map(self.map.as_str()))
    }
}
