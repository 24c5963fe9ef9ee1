//! The one way every kinofleet process creates its iceoryx2 node, so that all of them use the
//! same iceoryx2 configuration from one documented place.
//!
//! iceoryx2 on its own looks for `config/iceoryx2.toml` in the working directory first, so two
//! processes started from different directories could disagree (different shared-memory roots
//! never see each other). kinofleet never reads the working directory: it uses iceoryx2's
//! built-in defaults, or the file named by [`CONFIG_ENV`] when that is set (for every process
//! of the fleet alike).

use super::error::IpcSetupError;
use iceoryx2::config::Config;
use iceoryx2::prelude::*;
use iceoryx2::service::Service;

/// Environment variable naming an iceoryx2 configuration file (TOML) for every kinofleet
/// process; unset: iceoryx2's built-in defaults.
pub const CONFIG_ENV: &str = "KINOFLEET_IOX2_CONFIG";

/// The iceoryx2 configuration: the file named by [`CONFIG_ENV`], or the built-in defaults.
pub fn iceoryx_config() -> Result<Config, IpcSetupError> {
    let Some(path) = std::env::var_os(CONFIG_ENV) else {
        return Ok(Config::default());
    };
    let shown = path.to_string_lossy().into_owned();
    let file = FilePath::new(path.as_encoded_bytes()).map_err(|_| IpcSetupError::Config {
        path: shown.clone(),
        reason: "not a valid file path".to_string(),
    })?;
    Config::from_file(&file).map_err(|e| IpcSetupError::Config {
        path: shown,
        reason: format!("{e:?}"),
    })
}

/// A node with the fleet's configuration ([`iceoryx_config`]). First the stale resources of
/// nodes whose process died (SIGKILL, power loss) are reclaimed, so a restarted process finds
/// its services free again: every service admits one publisher, its owner.
pub fn open_node() -> Result<Node<ipc::Service>, IpcSetupError> {
    open_node_of::<ipc::Service>()
}

/// [`open_node`] for another service variant; the executor's loop uses
/// `ipc_threadsafe::Service`, whose ports another thread may create and hand over (it talks
/// to `ipc` processes over the same shared memory).
pub fn open_node_of<S: Service>() -> Result<Node<S>, IpcSetupError> {
    let config = iceoryx_config()?;
    reclaim_dead_nodes(&config);
    Ok(NodeBuilder::new().config(&config).create::<S>()?)
}

/// Removes what dead nodes left behind (iceoryx2's dead-node cleanup); best effort: a node
/// another process is cleaning up, or one without permission, is left alone.
fn reclaim_dead_nodes(config: &Config) {
    let _ = Node::<ipc::Service>::list(config, |state| {
        if let NodeState::Dead(view) = state {
            let _ = view.try_remove_stale_resources();
        }
        CallbackProgression::Continue
    });
}
