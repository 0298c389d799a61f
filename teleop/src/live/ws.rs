//! A Foxglove WebSocket server (subprotocol `foxglove.websocket.v1`, the Foxglove
//! WebSocket protocol's spec): a client is sent `serverInfo` and an `advertise` of every
//! channel, may `subscribe` and `unsubscribe`, and gets each message of a channel it
//! subscribed to as a binary *Message Data* frame (opcode `0x01`, the subscription id
//! `u32`, the log time `u64` ns, the payload; little-endian). The server runs on its own
//! thread; [`Publisher::send`] never waits: a client that falls behind loses messages.
//!
//! What a client asked for is a pure state machine ([`Subscriptions`]), unit-tested
//! without sockets.

use anyhow::Context;
use futures_util::{SinkExt, StreamExt};
use std::collections::BTreeMap;
use std::net::SocketAddr;
use std::sync::Arc;
use tokio::sync::broadcast;
use tokio_tungstenite::tungstenite::handshake::server::{ErrorResponse, Request, Response};
use tokio_tungstenite::tungstenite::Message;

/// The subprotocol a client must offer.
pub const SUBPROTOCOL: &str = "foxglove.websocket.v1";
/// Messages queued for a client before the oldest are dropped.
const QUEUE: usize = 4096;

/// A channel as advertised.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
#[serde(rename_all = "camelCase")]
pub struct Channel {
    pub id: u32,
    pub topic: String,
    pub encoding: String,
    pub schema_name: String,
    pub schema: String,
    pub schema_encoding: String,
}

/// One message for the subscribers of a channel.
#[derive(Debug)]
struct Outgoing {
    channel: u32,
    log_time_ns: u64,
    payload: Vec<u8>,
}

/// Hands messages to the server's clients; cheap to clone.
#[derive(Debug, Clone)]
pub struct Publisher {
    tx: broadcast::Sender<Arc<Outgoing>>,
}

impl Publisher {
    /// Queues `payload` for every client subscribed to `channel`; never waits.
    pub fn send(&self, channel: u32, log_time_ns: u64, payload: Vec<u8>) {
        let _ = self.tx.send(Arc::new(Outgoing { channel, log_time_ns, payload }));
    }
}

/// A running server: bound, serving on its own thread until the process ends.
#[derive(Debug)]
pub struct Server {
    pub addr: SocketAddr,
    publisher: Publisher,
}

impl Server {
    /// Binds `addr` (an error names it) and serves `channels` from a thread of its own.
    pub fn start(addr: SocketAddr, channels: Vec<Channel>) -> anyhow::Result<Server> {
        let listener = std::net::TcpListener::bind(addr).with_context(|| format!("--live {addr}: cannot listen"))?;
        listener.set_nonblocking(true)?;
        let addr = listener.local_addr()?;
        let (tx, _) = broadcast::channel(QUEUE);
        let publisher = Publisher { tx: tx.clone() };
        let channels = Arc::new(channels);
        let runtime = tokio::runtime::Builder::new_current_thread().enable_all().build()?;
        std::thread::Builder::new().name("live-view".into()).spawn(move || {
            runtime.block_on(async move {
                let listener = match tokio::net::TcpListener::from_std(listener) {
                    Ok(l) => l,
                    Err(e) => return tracing::error!("live view: {e}"),
                };
                while let Ok((stream, peer)) = listener.accept().await {
                    let (rx, channels) = (tx.subscribe(), channels.clone());
                    tokio::spawn(async move {
                        match serve(stream, rx, &channels).await {
                            Ok(()) => tracing::info!("live view: {peer} left"),
                            Err(e) => tracing::warn!("live view: {peer}: {e:#}"),
                        }
                    });
                }
            })
        })?;
        Ok(Server { addr, publisher })
    }

    pub fn publisher(&self) -> Publisher {
        self.publisher.clone()
    }
}

/// One client: the handshake with the subprotocol, serverInfo and advertise, then its
/// requests and its channels' messages until it leaves.
async fn serve(
    stream: tokio::net::TcpStream,
    mut rx: broadcast::Receiver<Arc<Outgoing>>,
    channels: &[Channel],
) -> anyhow::Result<()> {
    stream.set_nodelay(true)?;
    let pick = |req: &Request, mut resp: Response| -> Result<Response, ErrorResponse> {
        let offered = req.headers().get("sec-websocket-protocol").and_then(|v| v.to_str().ok()).unwrap_or("");
        if offered.split(',').any(|p| p.trim() == SUBPROTOCOL) {
            resp.headers_mut().insert("sec-websocket-protocol", SUBPROTOCOL.parse().expect("a header value"));
            Ok(resp)
        } else {
            let mut refused = ErrorResponse::new(Some(format!("offer the subprotocol {SUBPROTOCOL}")));
            *refused.status_mut() = tokio_tungstenite::tungstenite::http::StatusCode::BAD_REQUEST;
            Err(refused)
        }
    };
    let ws = tokio_tungstenite::accept_hdr_async(stream, pick).await.context("WebSocket handshake")?;
    let (mut sink, mut incoming) = ws.split();
    let info = serde_json::json!({
        "op": "serverInfo", "name": "teleop run --live", "capabilities": [],
        "metadata": {}, "sessionId": format!("{}", runtime::clock::now_unix_ns()),
    });
    sink.send(Message::text(info.to_string())).await?;
    let advertise = serde_json::json!({ "op": "advertise", "channels": channels });
    sink.send(Message::text(advertise.to_string())).await?;
    let mut subs = Subscriptions::default();
    let mut lagged = 0u64;
    loop {
        tokio::select! {
            msg = incoming.next() => match msg {
                Some(Ok(Message::Text(t))) => {
                    if let Err(why) = subs.handle(&t, channels) {
                        let status = serde_json::json!({ "op": "status", "level": 1, "message": why.to_string() });
                        sink.send(Message::text(status.to_string())).await?;
                    }
                }
                Some(Ok(Message::Close(_))) | None => return Ok(()),
                Some(Ok(_)) => {}
                Some(Err(e)) => return Err(e.into()),
            },
            out = rx.recv() => match out {
                Ok(out) => {
                    for sub in subs.of(out.channel) {
                        sink.send(Message::binary(message_data(sub, out.log_time_ns, &out.payload))).await?;
                    }
                }
                Err(broadcast::error::RecvError::Lagged(n)) => {
                    lagged += n;
                    tracing::warn!("live view: a client fell behind; {lagged} messages dropped for it so far");
                }
                Err(broadcast::error::RecvError::Closed) => return Ok(()),
            },
        }
    }
}

/// A *Message Data* frame: `0x01`, subscription id, log time, payload.
pub fn message_data(subscription: u32, log_time_ns: u64, payload: &[u8]) -> Vec<u8> {
    let mut frame = Vec::with_capacity(13 + payload.len());
    frame.push(0x01);
    frame.extend(subscription.to_le_bytes());
    frame.extend(log_time_ns.to_le_bytes());
    frame.extend(payload);
    frame
}

/// A client's subscriptions: subscription id -> channel id.
#[derive(Debug, Default, PartialEq)]
pub struct Subscriptions {
    by_id: BTreeMap<u32, u32>,
}

#[derive(serde::Deserialize)]
#[serde(rename_all = "camelCase")]
struct Subscription {
    id: u32,
    channel_id: u32,
}

#[derive(serde::Deserialize)]
#[serde(tag = "op", rename_all = "camelCase")]
enum Request_ {
    Subscribe {
        subscriptions: Vec<Subscription>,
    },
    #[serde(rename_all = "camelCase")]
    Unsubscribe {
        subscription_ids: Vec<u32>,
    },
}

/// One part of a client's request that was not applied.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum Refusal {
    #[error("no channel {0}")]
    NoChannel(u32),
    #[error("subscription id {0} is in use")]
    IdInUse(u32),
    #[error("no subscription {0}")]
    NoSubscription(u32),
}

/// A client's text message that was not (wholly) applied.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum RequestError {
    /// Not a request this server knows (`reason` is the JSON parser's), with its text.
    #[error("not understood: {reason}: {text}")]
    NotUnderstood { reason: String, text: String },
    /// What was refused, in the message's order; the rest was applied.
    #[error("{}", .0.iter().map(Refusal::to_string).collect::<Vec<_>>().join("; "))]
    Refused(Vec<Refusal>),
}

impl Subscriptions {
    /// Applies one text message of the client; an error says what was refused (the
    /// rest of the message is applied).
    pub fn handle(&mut self, text: &str, channels: &[Channel]) -> Result<(), RequestError> {
        let request: Request_ = serde_json::from_str(text)
            .map_err(|e| RequestError::NotUnderstood { reason: e.to_string(), text: text.to_string() })?;
        let mut refused = Vec::new();
        match request {
            Request_::Subscribe { subscriptions } => {
                for s in subscriptions {
                    if !channels.iter().any(|c| c.id == s.channel_id) {
                        refused.push(Refusal::NoChannel(s.channel_id));
                        continue;
                    }
                    match self.by_id.entry(s.id) {
                        std::collections::btree_map::Entry::Occupied(_) => {
                            refused.push(Refusal::IdInUse(s.id));
                        }
                        std::collections::btree_map::Entry::Vacant(v) => {
                            v.insert(s.channel_id);
                        }
                    }
                }
            }
            Request_::Unsubscribe { subscription_ids } => {
                for id in subscription_ids {
                    if self.by_id.remove(&id).is_none() {
                        refused.push(Refusal::NoSubscription(id));
                    }
                }
            }
        }
        if refused.is_empty() {
            Ok(())
        } else {
            Err(RequestError::Refused(refused))
        }
    }

    /// The subscriptions to `channel`.
    pub fn of(&self, channel: u32) -> impl Iterator<Item = u32> + '_ {
        self.by_id.iter().filter(move |(_, c)| **c == channel).map(|(s, _)| *s)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn channel(id: u32) -> Channel {
        Channel {
            id,
            topic: format!("/t{id}"),
            encoding: "cdr".into(),
            schema_name: "teleop/msg/X".into(),
            schema: "float64 x\n".into(),
            schema_encoding: "ros2msg".into(),
        }
    }

    #[test]
    fn subscribe_and_unsubscribe_follow_the_spec_and_refusals_are_named() {
        let chans = [channel(1), channel(2)];
        let mut s = Subscriptions::default();
        let sub = r#"{"op":"subscribe","subscriptions":[{"id":0,"channelId":2},{"id":7,"channelId":2},{"id":1,"channelId":9}]}"#;
        assert_eq!(s.handle(sub, &chans), Err(RequestError::Refused(vec![Refusal::NoChannel(9)])));
        assert_eq!(s.of(2).collect::<Vec<_>>(), [0, 7]);
        assert_eq!(s.of(1).count(), 0);
        let again = r#"{"op":"subscribe","subscriptions":[{"id":7,"channelId":1}]}"#;
        assert_eq!(s.handle(again, &chans), Err(RequestError::Refused(vec![Refusal::IdInUse(7)])));
        assert_eq!(
            s.handle(r#"{"op":"unsubscribe","subscriptionIds":[0,5]}"#, &chans),
            Err(RequestError::Refused(vec![Refusal::NoSubscription(5)]))
        );
        let two = r#"{"op":"subscribe","subscriptions":[{"id":7,"channelId":2},{"id":8,"channelId":3}]}"#;
        assert_eq!(s.handle(two, &chans).unwrap_err().to_string(), "subscription id 7 is in use; no channel 3");
        assert_eq!(s.of(2).collect::<Vec<_>>(), [7]);
        assert!(s.handle(r#"{"op":"getParameters"}"#, &chans).unwrap_err().to_string().starts_with("not understood"));
    }

    #[test]
    fn message_data_frames_are_little_endian_with_opcode_1() {
        let f = message_data(0x0102_0304, 0x0a0b_0c0d_0e0f_1011, &[9, 8]);
        assert_eq!(f, [1, 4, 3, 2, 1, 0x11, 0x10, 0x0f, 0x0e, 0x0d, 0x0c, 0x0b, 0x0a, 9, 8]);
    }

    #[test]
    fn the_advertised_channel_has_the_spec_field_names() {
        let v = serde_json::to_value(channel(3)).unwrap();
        let keys: Vec<&str> = v.as_object().unwrap().keys().map(String::as_str).collect();
        assert_eq!(keys, ["encoding", "id", "schema", "schemaEncoding", "schemaName", "topic"]);
    }
}
