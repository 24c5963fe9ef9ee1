//! MQTT for the master control and for simulated vehicles: a client ([`MqttEndpoint`], on
//! rumqttc) that re-subscribes and republishes its announcements after every reconnect, and
//! an embedded broker ([`EmbeddedBroker`], rumqttd) so a new user needs nothing installed.
//!
//! When to use: [`MqttEndpoint::connect`] once per vehicle or master control;
//! [`EmbeddedBroker::start`] unless the fleet has its own broker (`--mqtt HOST:PORT`).

use rumqttc::{Client, Event, LastWill, MqttOptions, Packet, QoS};
use std::net::{SocketAddr, TcpListener, TcpStream, ToSocketAddrs};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, mpsc};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

/// Largest MQTT packet sent or received, bytes: an order of a long route with its NURBS runs
/// to a few hundred kB.
pub const MAX_PACKET: usize = 8 << 20;
/// Keep-alive interval: a silent client is dropped (and its last will sent) after 1.5 times
/// this.
pub const KEEP_ALIVE: Duration = Duration::from_secs(5);
/// How long [`MqttEndpoint::connect`] waits for the broker to accept.
pub const CONNECT_TIMEOUT: Duration = Duration::from_secs(10);
/// Pause after a failed connection attempt before the next.
const RETRY: Duration = Duration::from_millis(100);

/// A message to publish.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Outgoing {
    /// Its topic.
    pub topic: String,
    /// Its payload (JSON for VDA 5050).
    pub payload: Vec<u8>,
    /// QoS 0 or 1.
    pub qos: u8,
    /// Whether the broker keeps it for later subscribers.
    pub retain: bool,
}

/// A message received.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Incoming {
    /// Its topic.
    pub topic: String,
    /// Its payload.
    pub payload: Vec<u8>,
}

/// How an endpoint connects.
#[derive(Debug, Clone)]
pub struct MqttSettings {
    /// The broker, `HOST:PORT`.
    pub broker: String,
    /// The MQTT client id (unique per broker).
    pub client_id: String,
    /// The last will the broker publishes if the connection ends without a DISCONNECT.
    pub will: Option<Outgoing>,
    /// Topic filters to subscribe to, with their QoS, after every (re)connect.
    pub subscriptions: Vec<(String, u8)>,
    /// Messages to publish after every (re)connect (a vehicle's `connection` ONLINE).
    pub announcements: Vec<Outgoing>,
}

/// Why [`MqttEndpoint::connect`] failed.
#[derive(Debug, thiserror::Error)]
pub enum MqttConnectError {
    /// `broker` is not `HOST:PORT`.
    #[error("broker address {0:?} is not HOST:PORT")]
    BadAddress(String),
    /// The broker did not accept within [`CONNECT_TIMEOUT`].
    #[error("no MQTT broker accepted a connection at {broker} within {timeout:?}: {last_error}")]
    Unreachable {
        /// The address tried.
        broker: String,
        /// How long it was tried.
        timeout: Duration,
        /// The last error seen.
        last_error: String,
    },
}

/// Why a message could not be handed to the client.
#[derive(Debug, thiserror::Error)]
#[error("MQTT publish to {topic} failed: {reason}")]
pub struct MqttPublishError {
    /// The topic.
    pub topic: String,
    /// Why.
    pub reason: String,
}

/// What an endpoint's network thread counts.
#[derive(Debug, Default)]
pub struct LinkCounters {
    /// Whether the broker has accepted the connection now.
    pub connected: AtomicBool,
    /// Connections accepted so far (1 + reconnects).
    pub connects: AtomicU64,
    /// Messages received.
    pub received: AtomicU64,
}

/// A connected MQTT client with its network thread.
pub struct MqttEndpoint {
    client: Client,
    incoming: mpsc::Receiver<Incoming>,
    counters: Arc<LinkCounters>,
    stop: Arc<AtomicBool>,
    thread: Option<JoinHandle<()>>,
}

fn qos(level: u8) -> QoS {
    if level == 0 {
        QoS::AtMostOnce
    } else {
        QoS::AtLeastOnce
    }
}

/// `HOST:PORT` split for rumqttc.
fn host_port(broker: &str) -> Result<(String, u16), MqttConnectError> {
    let bad = || MqttConnectError::BadAddress(broker.to_string());
    let (host, port) = broker.rsplit_once(':').ok_or_else(bad)?;
    let port = port.parse().map_err(|_| bad())?;
    if host.is_empty() {
        return Err(bad());
    }
    Ok((host.to_string(), port))
}

impl MqttEndpoint {
    /// Connects to the broker and starts the network thread; returns once the broker has
    /// accepted (the subscriptions are requested then, and the announcements published).
    pub fn connect(settings: MqttSettings) -> Result<MqttEndpoint, MqttConnectError> {
        let (host, port) = host_port(&settings.broker)?;
        let broker = settings.broker.clone();
        let mut options = MqttOptions::new(settings.client_id.clone(), host, port);
        options
            .set_keep_alive(KEEP_ALIVE)
            .set_max_packet_size(MAX_PACKET, MAX_PACKET)
            .set_clean_session(true);
        if let Some(will) = &settings.will {
            options.set_last_will(LastWill::new(
                will.topic.clone(),
                will.payload.clone(),
                qos(will.qos),
                will.retain,
            ));
        }
        let (client, mut connection) = Client::new(options, 1024);
        let (tx, incoming) = mpsc::channel();
        let counters = Arc::new(LinkCounters::default());
        let stop = Arc::new(AtomicBool::new(false));
        let last_error = Arc::new(std::sync::Mutex::new(String::from("none yet")));
        let thread = {
            let (client, counters, stop, last_error) = (
                client.clone(),
                counters.clone(),
                stop.clone(),
                last_error.clone(),
            );
            std::thread::Builder::new()
                .name("mqtt".into())
                .spawn(move || {
                    for event in connection.iter() {
                        if stop.load(Ordering::Acquire) {
                            break;
                        }
                        match event {
                            Ok(Event::Incoming(Packet::Publish(p))) => {
                                counters.received.fetch_add(1, Ordering::Relaxed);
                                let message = Incoming {
                                    topic: p.topic,
                                    payload: p.payload.to_vec(),
                                };
                                if tx.send(message).is_err() {
                                    break;
                                }
                            }
                            Ok(Event::Incoming(Packet::ConnAck(_))) => {
                                on_connect(&client, &settings);
                                counters.connects.fetch_add(1, Ordering::Relaxed);
                                counters.connected.store(true, Ordering::Release);
                            }
                            Ok(_) => {}
                            Err(e) => {
                                counters.connected.store(false, Ordering::Release);
                                if let Ok(mut last) = last_error.lock() {
                                    *last = e.to_string();
                                }
                                std::thread::sleep(RETRY);
                            }
                        }
                    }
                })
                .map_err(|e| MqttConnectError::Unreachable {
                    broker: broker.clone(),
                    timeout: Duration::ZERO,
                    last_error: format!("cannot start the network thread: {e}"),
                })?
        };
        let endpoint = MqttEndpoint {
            client,
            incoming,
            counters,
            stop,
            thread: Some(thread),
        };
        let started = Instant::now();
        while !endpoint.counters.connected.load(Ordering::Acquire) {
            if started.elapsed() > CONNECT_TIMEOUT {
                return Err(MqttConnectError::Unreachable {
                    broker,
                    timeout: CONNECT_TIMEOUT,
                    last_error: last_error.lock().map(|s| s.clone()).unwrap_or_default(),
                });
            }
            std::thread::sleep(Duration::from_millis(5));
        }
        Ok(endpoint)
    }

    /// Hands a message to the client (it is sent by the network thread; never blocks).
    pub fn publish(&self, message: Outgoing) -> Result<(), MqttPublishError> {
        self.client
            .try_publish(
                message.topic.clone(),
                qos(message.qos),
                message.retain,
                message.payload,
            )
            .map_err(|e| MqttPublishError {
                topic: message.topic,
                reason: e.to_string(),
            })
    }

    /// The next message received, if any.
    pub fn try_recv(&self) -> Option<Incoming> {
        self.incoming.try_recv().ok()
    }

    /// The next message received within `timeout`.
    pub fn recv_timeout(&self, timeout: Duration) -> Option<Incoming> {
        self.incoming.recv_timeout(timeout).ok()
    }

    /// What the network thread counts.
    pub fn counters(&self) -> &LinkCounters {
        &self.counters
    }

    /// Ends the connection cleanly (DISCONNECT: the broker does not send the last will).
    pub fn disconnect(mut self) {
        let _ = self.client.disconnect();
        // The DISCONNECT goes out on the network thread's next poll.
        std::thread::sleep(Duration::from_millis(50));
        self.end();
    }

    /// Drops the connection without a DISCONNECT, as a vehicle that loses its network does:
    /// the broker publishes the last will.
    pub fn drop_connection(mut self) {
        self.end();
    }

    fn end(&mut self) {
        self.stop.store(true, Ordering::Release);
        // Wakes the network thread if it is waiting for the broker.
        let _ = self
            .client
            .try_publish("kinofleet/wake", QoS::AtMostOnce, false, Vec::new());
        if let Some(thread) = self.thread.take() {
            let _ = thread.join();
        }
    }
}

impl Drop for MqttEndpoint {
    fn drop(&mut self) {
        self.end();
    }
}

/// After every accepted connection: subscribe, then announce.
fn on_connect(client: &Client, settings: &MqttSettings) {
    for (filter, level) in &settings.subscriptions {
        let _ = client.try_subscribe(filter.clone(), qos(*level));
    }
    for message in &settings.announcements {
        let _ = client.try_publish(
            message.topic.clone(),
            qos(message.qos),
            message.retain,
            message.payload.clone(),
        );
    }
}

/// Why the embedded broker did not start.
#[derive(Debug, thiserror::Error)]
pub enum BrokerStartError {
    /// The address cannot be listened on (in use, or not this machine's).
    #[error("cannot listen on {addr}: {reason}")]
    Listen {
        /// The address.
        addr: String,
        /// Why.
        reason: String,
    },
    /// It did not accept connections within [`CONNECT_TIMEOUT`].
    #[error("the embedded MQTT broker on {0} did not come up")]
    NotUp(SocketAddr),
}

/// An MQTT broker (rumqttd, MQTT 3.1.1) running on threads of this process.
#[derive(Debug)]
pub struct EmbeddedBroker {
    /// Where it listens.
    pub addr: SocketAddr,
}

impl EmbeddedBroker {
    /// Starts a broker on `listen` (`HOST:PORT`; port 0 picks a free one) and returns once
    /// it accepts connections.
    pub fn start(listen: &str) -> Result<EmbeddedBroker, BrokerStartError> {
        let fail = |reason: String| BrokerStartError::Listen {
            addr: listen.to_string(),
            reason,
        };
        let wanted = listen
            .to_socket_addrs()
            .map_err(|e| fail(e.to_string()))?
            .next()
            .ok_or_else(|| fail("no address".into()))?;
        // Bind once ourselves: a port in use is an error here, not a silent broker thread
        // failure, and port 0 becomes a real one.
        let addr = TcpListener::bind(wanted)
            .and_then(|l| l.local_addr())
            .map_err(|e| fail(e.to_string()))?;
        let config = broker_config(addr);
        std::thread::Builder::new()
            .name("mqtt-broker".into())
            .spawn(move || {
                let mut broker = rumqttd::Broker::new(config);
                if let Err(e) = broker.start() {
                    eprintln!("kinofleet: the embedded MQTT broker stopped: {e}");
                }
            })
            .map_err(|e| fail(e.to_string()))?;
        let started = Instant::now();
        while TcpStream::connect_timeout(&addr, Duration::from_millis(100)).is_err() {
            if started.elapsed() > CONNECT_TIMEOUT {
                return Err(BrokerStartError::NotUp(addr));
            }
            std::thread::sleep(Duration::from_millis(10));
        }
        Ok(EmbeddedBroker { addr })
    }
}

/// rumqttd's settings for one MQTT 3.1.1 listener on `addr`.
fn broker_config(addr: SocketAddr) -> rumqttd::Config {
    let connections = rumqttd::ConnectionSettings {
        connection_timeout_ms: 10_000,
        max_payload_size: MAX_PACKET,
        max_inflight_count: 500,
        auth: None,
        external_auth: None,
        dynamic_filters: true,
    };
    let server = rumqttd::ServerSettings {
        name: "kinofleet".into(),
        listen: addr,
        tls: None,
        next_connection_delay_ms: 1,
        connections,
    };
    rumqttd::Config {
        router: rumqttd::RouterConfig {
            max_connections: 10_000,
            max_outgoing_packet_count: 2000,
            max_segment_size: 64 << 20,
            max_segment_count: 10,
            custom_segment: None,
            initialized_filters: None,
            shared_subscriptions_strategy: Default::default(),
        },
        v4: Some([("kinofleet".to_string(), server)].into_iter().collect()),
        ..Default::default()
    }
}
