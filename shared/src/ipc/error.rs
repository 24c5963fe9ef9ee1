//! Typed errors of setting up iceoryx2 ports, one per step, with iceoryx2's own error enums
//! kept as sources (not flattened into strings), so callers can match on them and `?` works
//! from every iceoryx2 call.

use iceoryx2::node::NodeCreationFailure;
use iceoryx2::port::publisher::PublisherCreateError;
use iceoryx2::port::subscriber::SubscriberCreateError;
use iceoryx2::service::builder::publish_subscribe::PublishSubscribeOpenOrCreateError;
use iceoryx2::service::builder::request_response::RequestResponseOpenOrCreateError;
use iceoryx2::service::port_factory::client::ClientCreateError;
use iceoryx2::service::port_factory::server::ServerCreateError;
use iceoryx2::service::service_name::ServiceNameError;

/// Why one of the fleet's services could not be opened.
#[derive(Debug, thiserror::Error)]
#[error("cannot open service {service}: {cause}")]
pub struct ServiceError {
    /// Its name.
    pub service: String,
    /// iceoryx2's reason.
    #[source]
    pub cause: ServiceOpenCause,
}

/// iceoryx2's reason a service could not be opened.
#[derive(Debug, thiserror::Error)]
pub enum ServiceOpenCause {
    /// The name is not a valid iceoryx2 service name.
    #[error("invalid service name ({0:?})")]
    Name(ServiceNameError),
    /// Opening or creating a publish-subscribe service failed (for example incompatible
    /// settings of a service another process created).
    #[error("{0}")]
    PublishSubscribe(#[from] PublishSubscribeOpenOrCreateError),
    /// Opening or creating a request-response service failed.
    #[error("{0}")]
    RequestResponse(#[from] RequestResponseOpenOrCreateError),
}

/// Why a process could not set up its iceoryx2 node, services and ports.
#[derive(Debug, thiserror::Error)]
pub enum IpcSetupError {
    /// The iceoryx2 configuration file named by `KINOFLEET_IOX2_CONFIG` cannot be used.
    #[error("iceoryx2 configuration {path}: {reason}")]
    Config {
        /// The file.
        path: String,
        /// Why.
        reason: String,
    },
    /// The node could not be created.
    #[error("cannot create the iceoryx2 node: {0}")]
    Node(#[from] NodeCreationFailure),
    /// A service could not be opened.
    #[error(transparent)]
    Service(#[from] ServiceError),
    /// A publisher could not be created (for example the service admits no more).
    #[error("cannot create a publisher: {0}")]
    Publisher(#[from] PublisherCreateError),
    /// A subscriber could not be created.
    #[error("cannot create a subscriber: {0}")]
    Subscriber(#[from] SubscriberCreateError),
    /// A request-response client could not be created.
    #[error("cannot create a client: {0}")]
    Client(#[from] ClientCreateError),
    /// A request-response server could not be created.
    #[error("cannot create a server: {0}")]
    Server(#[from] ServerCreateError),
}
