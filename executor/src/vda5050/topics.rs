//! MQTT topics as VDA 5050 defines them, `interfaceName/majorVersion/manufacturer/
//! serialNumber/topic`, and the QoS and retain flag the spec asks of each (section 6.2: QoS 0
//! for everything but `connection`, which is QoS 1 and retained).

/// The interface name kinofleet uses (the spec's example, what most vehicles expect).
pub const INTERFACE_NAME: &str = "uagv";
/// The major version in topics.
pub const MAJOR_VERSION: &str = "v2";

/// The topics of one vehicle.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Topic {
    /// Master control to vehicle: the order.
    Order,
    /// Master control to vehicle: instant actions.
    InstantActions,
    /// Vehicle to master control: its state.
    State,
    /// Vehicle to master control: its position at a higher rate (not acted on).
    Visualization,
    /// Vehicle (and broker, as its last will) to master control: online or not.
    Connection,
    /// Vehicle to master control: its capabilities.
    Factsheet,
}

impl Topic {
    /// Every topic.
    pub const ALL: [Topic; 6] = [
        Topic::Order,
        Topic::InstantActions,
        Topic::State,
        Topic::Visualization,
        Topic::Connection,
        Topic::Factsheet,
    ];

    /// The topic's last level.
    pub fn name(self) -> &'static str {
        match self {
            Topic::Order => "order",
            Topic::InstantActions => "instantActions",
            Topic::State => "state",
            Topic::Visualization => "visualization",
            Topic::Connection => "connection",
            Topic::Factsheet => "factsheet",
        }
    }

    /// The MQTT QoS level the spec asks for (0 or 1).
    pub fn qos(self) -> u8 {
        u8::from(self == Topic::Connection)
    }

    /// Whether messages on it are retained.
    pub fn retained(self) -> bool {
        matches!(self, Topic::Connection | Topic::Factsheet)
    }

    /// The full topic of `manufacturer`/`serial_number`.
    pub fn of(self, manufacturer: &str, serial_number: &str) -> String {
        format!(
            "{INTERFACE_NAME}/{MAJOR_VERSION}/{manufacturer}/{serial_number}/{}",
            self.name()
        )
    }

    /// The subscription filter for this topic of every vehicle of `manufacturer`.
    pub fn of_every_vehicle(self, manufacturer: &str) -> String {
        format!(
            "{INTERFACE_NAME}/{MAJOR_VERSION}/{manufacturer}/+/{}",
            self.name()
        )
    }

    /// Splits a full topic into manufacturer, serial number and topic (`None`: not a VDA
    /// 5050 topic of this interface and version).
    pub fn parse(topic: &str) -> Option<(&str, &str, Topic)> {
        let mut levels = topic.split('/');
        let (interface, version, manufacturer, serial, name) = (
            levels.next()?,
            levels.next()?,
            levels.next()?,
            levels.next()?,
            levels.next()?,
        );
        if levels.next().is_some() || interface != INTERFACE_NAME || version != MAJOR_VERSION {
            return None;
        }
        let topic = Topic::ALL.into_iter().find(|t| t.name() == name)?;
        Some((manufacturer, serial, topic))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_topic_round_trips_and_foreign_ones_are_refused() {
        for t in Topic::ALL {
            let full = t.of("KIT", "0001");
            assert_eq!(Topic::parse(&full), Some(("KIT", "0001", t)));
        }
        assert_eq!(Topic::parse("uagv/v1/KIT/0001/state"), None);
        assert_eq!(Topic::parse("uagv/v2/KIT/0001/state/extra"), None);
        assert_eq!(Topic::parse("uagv/v2/KIT/0001/nonsense"), None);
        assert_eq!(Topic::Order.of("KIT", "0001"), "uagv/v2/KIT/0001/order");
        assert_eq!(Topic::Connection.qos(), 1);
        assert_eq!(Topic::State.qos(), 0);
    }
}
