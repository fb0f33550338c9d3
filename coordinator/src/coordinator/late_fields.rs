//! `network.fields_delay` on the coordinator's side: fields computed at tick k are published
//! at tick k + F (ARCHITECTURE.md, "Network effects"), a FIFO of the versions still in flight.
//!
//! The first fields of a run are visible at once: the mission is loaded before the first tick
//! (an agent cannot step without fields), and only its changes arrive late.
use ringswarm_proto::msg::MissionFields;
use std::collections::VecDeque;

#[derive(Debug, Clone)]
pub(crate) struct LateFields {
    delay: u64,
    in_flight: VecDeque<(u64, MissionFields)>,
    visible: Option<MissionFields>,
    newest: Option<u64>,
}

impl LateFields {
    pub(crate) fn new(delay: u64) -> Self {
        Self {
            delay,
            in_flight: VecDeque::new(),
            visible: None,
            newest: None,
        }
    }

    /// The fields the agents may see at `tick`, given the newest computed ones.
    pub(crate) fn at(&mut self, tick: u64, newest: &MissionFields) -> &MissionFields {
        if self.newest != Some(newest.version) {
            self.newest = Some(newest.version);
            if self.visible.is_some() {
                self.in_flight
                    .push_back((tick.saturating_add(self.delay), newest.clone()));
            }
        }
        while self.in_flight.front().is_some_and(|(due, _)| *due <= tick) {
            self.visible = self.in_flight.pop_front().map(|(_, f)| f);
        }
        self.visible.get_or_insert_with(|| newest.clone())
    }

    /// The fields last returned by [`LateFields::at`].
    pub(crate) fn visible(&self) -> Option<&MissionFields> {
        self.visible.as_ref()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn fields(version: u64) -> MissionFields {
        MissionFields {
            version,
            ..MissionFields::default()
        }
    }

    #[test]
    fn changes_arrive_f_ticks_late_and_the_first_fields_at_once() {
        let mut l = LateFields::new(3);
        assert_eq!(l.at(0, &fields(1)).version, 1);
        assert_eq!(l.at(1, &fields(2)).version, 1);
        assert_eq!(l.at(2, &fields(3)).version, 1);
        assert_eq!(l.at(3, &fields(3)).version, 1);
        assert_eq!(l.at(4, &fields(3)).version, 2);
        assert_eq!(l.at(5, &fields(3)).version, 3);
        assert_eq!(l.at(50, &fields(3)).version, 3);
    }
}
