//! [`Client::events`]: the change feed, `GET /v1/events` (server-sent
//! events, parsed by `eventsource-stream`).

use cograph_core::wire::api::{ErrorBody, MapChange};
use eventsource_stream::Eventsource;
use futures_util::StreamExt;
use futures_util::stream::BoxStream;

use crate::{Client, ClientError};

impl Client {
    /// Every change to the global map as it happens, the first a snapshot
    /// of the whole map (the same feed as gRPC `WatchMap`). It ends with an
    /// error when the token is revoked or the connection drops.
    pub async fn events(
        &self,
    ) -> Result<BoxStream<'static, Result<MapChange, ClientError>>, ClientError> {
        let r = self
            .http
            .get(self.map_url("/events"))
            .header(reqwest::header::ACCEPT, "text/event-stream")
            .send()
            .await?;
        if !r.status().is_success() {
            // An error answer: its body says why.
            return Err(Self::answer::<serde_json::Value>(r).await.err().unwrap_or(
                ClientError::Unexpected {
                    status: 200,
                    text: "not an event stream".into(),
                },
            ));
        }
        Ok(r.bytes_stream()
            .eventsource()
            .filter_map(|e| async move {
                let unexpected = |text: String| ClientError::Unexpected { status: 200, text };
                match e {
                    Ok(ev) if ev.event == "change" => {
                        Some(serde_json::from_str(&ev.data).map_err(|_| unexpected(ev.data)))
                    }
                    Ok(ev) if ev.event == "revoked" => {
                        Some(Err(match serde_json::from_str::<ErrorBody>(&ev.data) {
                            Ok(body) => ClientError::Api {
                                status: 401,
                                body,
                                retry_after: None,
                            },
                            Err(_) => unexpected(ev.data),
                        }))
                    }
                    // Keep-alive comments and other events.
                    Ok(_) => None,
                    Err(e) => Some(Err(unexpected(format!("the event stream broke: {e}")))),
                }
            })
            .boxed())
    }
}
