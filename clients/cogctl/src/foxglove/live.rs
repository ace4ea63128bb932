//! `cogctl view`: the team map served live to Foxglove by the Foxglove SDK's
//! WebSocket server, on a loopback port.
//!
//! It follows the service's change feed (`GET /v1/events`) and publishes:
//! - `/cograph/map`: `foxglove.SceneUpdate`, each change as it comes (a
//!   subscriber first gets the whole map) ([`scene`]);
//! - `/tf`: `foxglove.FrameTransforms`, each aligned robot's frame in the
//!   map frame, after every change;
//! - `/cograph/hits`: `foxglove.SceneUpdate`, the hits of the standing
//!   `--query` texts, asked again after every change.

use std::sync::Arc;

use anyhow::Context;
use clap::Args;
use cograph_client::{Client, ClientError};
use cograph_core::wire::api::{MapChange, QueryRequest};
use foxglove::messages::{FrameTransforms, SceneUpdate};
use foxglove::websocket::{ChannelView, Client as Viewer, ServerListener};
use foxglove::{Channel, WebSocketServer};
use futures_util::StreamExt;
use futures_util::stream::BoxStream;
use tokio::sync::mpsc;

use super::scene::{self, MapState};
use super::{HITS_TOPIC, MAP_TOPIC, TF_TOPIC};
use crate::server_arg::ServerArg;

/// Options of `cogctl view`.
#[derive(Args, Debug)]
pub struct ViewArgs {
    /// Port of the Foxglove WebSocket server (0: a free one, printed).
    #[arg(long, default_value_t = 8765)]
    port: u16,
    /// Address to listen on. The protocol has no access control: keep it on
    /// loopback unless the network is trusted.
    #[arg(long, default_value = "127.0.0.1")]
    host: String,
    /// A standing query in words, its hits shown on /cograph/hits and asked
    /// again after every change; may be repeated.
    #[arg(long = "query", value_name = "TEXT")]
    queries: Vec<String>,
    /// Hits per standing query.
    #[arg(short, long, default_value_t = 3)]
    k: usize,
    #[command(flatten)]
    server: ServerArg,
}

// Tells the loop which topic a viewer just subscribed to, so that it sends
// the whole state there (the protocol only forwards what is logged after).
struct Subscribed(mpsc::UnboundedSender<String>);

impl ServerListener for Subscribed {
    fn on_subscribe(&self, _client: Viewer, channel: ChannelView) {
        // The loop ended: nothing to send.
        let _ = self.0.send(channel.topic().to_owned());
    }
}

// What the loop publishes on.
struct Channels {
    map: Channel<SceneUpdate>,
    tf: Channel<FrameTransforms>,
    hits: Channel<SceneUpdate>,
}

/// Runs `cogctl view` until Ctrl-C. A feed that breaks (the service
/// restarting) is followed again; a refusal (a revoked token) ends it.
pub fn run(a: ViewArgs) -> anyhow::Result<()> {
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .context("starting the async runtime")?;
    rt.block_on(serve(a))
}

async fn serve(a: ViewArgs) -> anyhow::Result<()> {
    let client = a.server.client()?;
    let Some(mut feed) = follow(&client).await? else {
        return Ok(());
    };
    let ctx = foxglove::Context::new();
    let channels = Channels {
        map: ctx.channel_builder(MAP_TOPIC).build(),
        tf: ctx.channel_builder(TF_TOPIC).build(),
        hits: ctx.channel_builder(HITS_TOPIC).build(),
    };
    let (tx, mut subscribed) = mpsc::unbounded_channel();
    let server = WebSocketServer::new()
        .name("cograph")
        .bind(a.host.clone(), a.port)
        .context(&ctx)
        .listener(Arc::new(Subscribed(tx)))
        .start()
        .await
        .with_context(|| format!("listening on {}:{}", a.host, a.port))?;
    // Scripts and tests read the port from this line.
    println!(
        "foxglove: ws://{}:{} (Foxglove: Open connection, Foxglove WebSocket), following {}",
        a.host,
        server.port(),
        client.base()
    );
    let mut state = MapState::default();
    let mut hits = Vec::new();
    loop {
        tokio::select! {
            change = feed.next() => {
                let change = match change {
                    Some(Ok(c)) => c,
                    Some(Err(e)) if e.status().is_some_and(|s| (400..500).contains(&s)) => {
                        return Err(e).context("the change feed");
                    }
                    broke => {
                        let why = match broke {
                            Some(Err(e)) => e.to_string(),
                            _ => "it ended".into(),
                        };
                        eprintln!("the change feed broke ({why}); following it again");
                        // Its first change is the whole map again.
                        match follow(&client).await? {
                            Some(f) => feed = f,
                            None => break,
                        }
                        continue;
                    }
                };
                state.apply(&change);
                channels.map.log(&scene::change_update(&state, &change));
                // The frames and hits wait for the next change when the
                // service cannot answer now.
                match refresh(&client, &channels, &a).await {
                    Ok(h) => hits = h,
                    Err(e) => eprintln!("{e:#}"),
                }
            }
            Some(topic) = subscribed.recv() => match topic.as_str() {
                MAP_TOPIC => channels.map.log(&scene::full_update(&state)),
                TF_TOPIC => match client.robots().await {
                    Ok(r) => channels.tf.log(&scene::transforms(&r)),
                    Err(e) => eprintln!("the robots: {e}"),
                },
                HITS_TOPIC => hits.iter().for_each(|h| channels.hits.log(h)),
                _ => {}
            },
            _ = tokio::signal::ctrl_c() => break,
        }
    }
    server.stop().wait().await;
    Ok(())
}

// The change feed, once the service answers (every second until then;
// None: Ctrl-C meanwhile); a refusal is an error.
async fn follow(
    client: &Client,
) -> anyhow::Result<Option<BoxStream<'static, Result<MapChange, ClientError>>>> {
    let mut said = false;
    loop {
        match client.events().await {
            Ok(feed) => return Ok(Some(feed)),
            Err(e) if e.is_retryable() => {
                if !said {
                    eprintln!("{}: {e}; trying every second", client.base());
                    said = true;
                }
                tokio::select! {
                    _ = tokio::time::sleep(std::time::Duration::from_secs(1)) => {}
                    _ = tokio::signal::ctrl_c() => return Ok(None),
                }
            }
            Err(e) => {
                return Err(e).with_context(|| format!("following {}/v1/events", client.base()));
            }
        }
    }
}

// The robots' frames and the standing queries' hits after a change (the
// hits returned for a viewer that subscribes later).
async fn refresh(
    client: &Client,
    channels: &Channels,
    a: &ViewArgs,
) -> anyhow::Result<Vec<SceneUpdate>> {
    let robots = client.robots().await.context("the robots")?;
    channels.tf.log(&scene::transforms(&robots));
    let mut updates = Vec::new();
    for text in &a.queries {
        let q = QueryRequest {
            embedding: Vec::new(),
            text: Some(text.clone()),
            k: a.k,
            robot: None,
            near: None,
            at: None,
            exact: false,
        };
        let answer = crate::service::ask(client, q).await?;
        let update = scene::hits_update(text, &answer.results);
        channels.hits.log(&update);
        updates.push(update);
    }
    Ok(updates)
}
