//! What a message from the network must be to be written into shared memory (PROTOCOL.md:
//! anything else is refused and counted), and which of those the run's end waits for.

use messages::bus::Topic;
use messages::reliable::SeqHeader;
use messages::wire::{self, Wire};
use messages::{TransitionMsg, WeightsHeader};

/// Whether a message from the network of `topic` that was written locally is traffic the
/// end of the run waits for (the gateway exits once the final state passed and nothing moved
/// for `idle_exit`). After the final state only what can still matter is: the flock host's
/// transitions sent again, the learner's weights and its acknowledgements for this host's
/// followers. States, broadcasts, commands and metrics then go to nobody who flies, and a peer
/// putting them without end would keep the gateway from ever exiting.
pub(crate) fn traffic_for_the_end(topic: Topic, after_the_final_state: bool) -> bool {
    !after_the_final_state || matches!(topic, Topic::Transition | Topic::Weights | Topic::Ack)
}

/// A Zenoh attachment that is not a transition's number (PROTOCOL.md: refused, counted).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct BadAttachment;

/// The number a transition from the network travels with: none without an attachment (a
/// third party's, taken as it comes), else its [`SeqHeader`]. Refused: any other length,
/// `floor > seq`, and `seq` u64::MAX (no sender counts that far, and the inbox's `seq + 1`
/// would wrap).
pub fn transition_number(attachment: Option<&[u8]>) -> Result<Option<SeqHeader>, BadAttachment> {
    match attachment {
        None => Ok(None),
        Some(b) => match SeqHeader::decode(b) {
            Some(h) if h.seq < u64::MAX => Ok(Some(h)),
            _ => Err(BadAttachment),
        },
    }
}

/// Whether a tick is of a seed family runs fly (training or test episodes).
pub(crate) fn known_family(t: &messages::Tick) -> bool {
    t.family == messages::FAMILY_TRAIN || t.family == messages::FAMILY_TEST
}

/// A transition from the network, if it is one a follower of a run of `followers` could
/// have made: decodable (this protocol), an observation's width (6, or 6 + 5 k up to 46),
/// finite numbers, an action in [-1, 1], a follower id 1..=followers, a seed family runs fly,
/// and numbers a follower process gives (none, or `seq` below u64::MAX and `floor <= seq`).
/// Whether its values are within the world's reach is the learner's to say.
pub fn transition_of_a_run(bytes: &[u8], followers: usize) -> Option<TransitionMsg> {
    let t = TransitionMsg::decode(bytes).ok()?;
    let (z, z_next) = (t.observation()?, t.next_observation()?);
    let observation = z.len() >= 6 && (z.len() - 6).is_multiple_of(5);
    let finite = z.iter().chain(z_next).all(|v| v.is_finite()) && t.reward.is_finite();
    let numbers = t.sender == 0 || (t.seq < u64::MAX && t.floor <= t.seq);
    let ok = observation
        && finite
        && (-1.0..=1.0).contains(&t.action)
        && (1..=followers).contains(&(t.follower as usize))
        && known_family(&t.tick)
        && numbers;
    ok.then_some(t)
}

/// A state slice from the network, if it is one a run could have sent: decodable, and of a
/// seed family runs fly (a leader or follower refuses any other, and the shutdown flag of
/// one must not end a learner's run).
pub fn states_of_a_run(bytes: &[u8]) -> Option<Vec<messages::UavState>> {
    wire::decode_states(bytes).ok().filter(|s| s.iter().all(|u| known_family(&u.tick)))
}

/// A weights blob from the network that is a whole actor, decoded: this protocol, a shape
/// its layout hash confirms, of an observation's inputs and one output, one finite parameter
/// per weight and bias of it. Anything else (a follower would refuse it, or fly NaN) is None.
pub fn flyable_weights(bytes: &[u8]) -> Option<(WeightsHeader, Vec<f32>)> {
    let (h, params) = wire::decode_weights(bytes).ok()?;
    let spec = messages::weights::spec_of(&h).ok()?;
    let (inputs, outputs) = (spec.sizes[0], spec.sizes[spec.sizes.len() - 1]);
    // An observation of a run is 6 values, or 6 + 5 k (k <= 8) in one plane; the action is one.
    let observation = (6..=messages::MAX_OBSERVATION).contains(&inputs) && (inputs - 6).is_multiple_of(5);
    let whole = params.len() == spec.num_params() && params.iter().all(|v| v.is_finite());
    (observation && outputs == 1 && whole).then_some((h, params))
}

#[cfg(test)]
mod tests {
    use super::*;
    use messages::flags;

    #[test]
    fn a_transition_number_is_its_seq_header_and_anything_else_is_refused() {
        let h = SeqHeader { sender: 7, seq: 100, floor: 90 };
        assert_eq!(transition_number(None), Ok(None), "a third party's: taken as it comes");
        assert_eq!(transition_number(Some(&h.encode())), Ok(Some(h)));
        assert_eq!(transition_number(Some(&[])), Err(BadAttachment));
        assert_eq!(transition_number(Some(&h.encode()[..23])), Err(BadAttachment));
        assert_eq!(transition_number(Some(&[h.encode(), h.encode()].concat())), Err(BadAttachment));
        let backwards = SeqHeader { sender: 7, seq: 1, floor: 2 };
        assert_eq!(transition_number(Some(&backwards.encode())), Err(BadAttachment));
        // The last number: refused, or the inbox's expected (seq + 1) would wrap to 0.
        let last = SeqHeader { sender: 7, seq: u64::MAX, floor: u64::MAX };
        assert_eq!(transition_number(Some(&last.encode())), Err(BadAttachment));
        let almost = SeqHeader { sender: 7, seq: u64::MAX - 1, floor: 0 };
        assert_eq!(transition_number(Some(&almost.encode())), Ok(Some(almost)));
    }

    /// What the flock host's gateway takes into the slot its followers' weights come from:
    /// only a whole actor a follower could fly. Garbage put after the learner's blob must
    /// not replace it (a deterministic follower waits for every version), nor NaN reach a
    /// follower (it would fly it).
    #[test]
    fn only_a_whole_actor_of_finite_parameters_is_taken_as_weights() {
        // A blob as PROTOCOL.md writes it: the header (the layout hash of the shape's text)
        // and `extra` parameters more than the shape has, each `value`.
        let blob = |sizes: &[u32], hidden: u32, value: f32, extra: isize| {
            let names = ["relu", "tanh", "identity"];
            let widths: Vec<String> = sizes.iter().map(|w| w.to_string()).collect();
            let text = format!("sizes={};hidden={};output=tanh", widths.join(","), names[hidden as usize]);
            let layout_hash =
                text.bytes().fold(0xcbf2_9ce4_8422_2325u64, |h, b| (h ^ b as u64).wrapping_mul(0x0000_0100_0000_01b3));
            let mut widths = [0; messages::MAX_LAYER_WIDTHS];
            widths[..sizes.len()].copy_from_slice(sizes);
            let h = WeightsHeader {
                protocol: messages::PROTOCOL_VERSION,
                layers: sizes.len() as u32,
                version: 7,
                layout_hash,
                sigma: 0.1,
                sizes: widths,
                hidden,
                output: 1,
            };
            let n: usize = sizes.windows(2).map(|w| (w[1] * (w[0] + 1)) as usize).sum();
            wire::encode_weights(&h, &vec![value; (n as isize + extra) as usize])
        };
        for (sizes, hidden) in [(&[6, 256, 256, 128, 1][..], 0), (&[6, 32, 1], 1), (&[26, 32, 1], 1)] {
            let (h, params) = flyable_weights(&blob(sizes, hidden, 0.5, 0)).expect("the learner's blob");
            assert_eq!(
                (h.version, h.sizes[0], params.len() * 4 + 72),
                (7, sizes[0], blob(sizes, hidden, 0.5, 0).len())
            );
            for bad in [f32::NAN, f32::INFINITY, f32::NEG_INFINITY] {
                assert_eq!(flyable_weights(&blob(sizes, hidden, bad, 0)), None, "{bad}");
            }
            assert_eq!(flyable_weights(&blob(sizes, hidden, 0.5, -1)), None, "one parameter short");
            assert_eq!(flyable_weights(&blob(sizes, hidden, 0.5, 1)), None, "one too many");
        }
        let mut other_protocol = blob(&[6, 32, 1], 1, 0.5, 0);
        other_protocol[0] = 3;
        assert_eq!(flyable_weights(&other_protocol), None);
        let mut wrong_hash = blob(&[6, 32, 1], 1, 0.5, 0);
        wrong_hash[16] ^= 1;
        assert_eq!(flyable_weights(&wrong_hash), None);
        // No observation's width (6, or 6 + 5 k up to 46), or not one action.
        for sizes in [&[7, 32, 1][..], &[51, 32, 1], &[6, 32, 2]] {
            assert_eq!(flyable_weights(&blob(sizes, 1, 0.5, 0)), None, "{sizes:?}");
        }
        assert_eq!(flyable_weights(&[]), None);
        assert_eq!(flyable_weights(&[0xab; 1000]), None);
    }

    /// What the learner host's gateway lets through to its learner: transitions a follower of
    /// the run could have made. Refused before the inbox: garbage starts no sender (each one
    /// acknowledged) and takes no room in the learner's buffer.
    #[test]
    fn only_transitions_a_follower_of_the_run_could_make_are_taken() {
        let mut good = TransitionMsg {
            tick: messages::Tick {
                protocol: messages::PROTOCOL_VERSION,
                family: messages::FAMILY_TRAIN,
                ..Default::default()
            },
            follower: 2,
            action: -1.0,
            reward: -3.0,
            sender: 9,
            seq: 4,
            floor: 2,
            ..Default::default()
        };
        good.set_observations(&[20.0, 5.0, 0.1, 0.0, 0.05, 0.0], &[19.0, 5.0, 0.1, 0.0, 0.05, 0.0]);
        assert_eq!(transition_of_a_run(&good.encode(), 2), Some(good));
        let wide = {
            let mut t = good;
            t.set_observations(&[0.5; 26], &[0.5; 26]);
            t
        };
        assert_eq!(transition_of_a_run(&wide.encode(), 2), Some(wide), "one plane, 4 neighbour slots");
        let unnumbered = TransitionMsg { sender: 0, seq: u64::MAX, floor: u64::MAX, ..good };
        assert_eq!(transition_of_a_run(&unnumbered.encode(), 2), Some(unnumbered));
        let bad: Vec<(&str, TransitionMsg)> = vec![
            ("another protocol", TransitionMsg { tick: messages::Tick { protocol: 3, ..good.tick }, ..good }),
            ("action 2", TransitionMsg { action: 2.0, ..good }),
            ("action NaN", TransitionMsg { action: f32::NAN, ..good }),
            ("reward -inf", TransitionMsg { reward: f32::NEG_INFINITY, ..good }),
            ("follower 0", TransitionMsg { follower: 0, ..good }),
            ("follower 3 of 2", TransitionMsg { follower: 3, ..good }),
            ("no family", TransitionMsg { tick: messages::Tick { family: 7, ..good.tick }, ..good }),
            ("width 0", TransitionMsg { inputs: 0, ..good }),
            ("width 7", TransitionMsg { inputs: 7, ..good }),
            ("width 47", TransitionMsg { inputs: 47, ..good }),
            ("seq u64::MAX", TransitionMsg { seq: u64::MAX, floor: 0, ..good }),
            ("floor > seq", TransitionMsg { seq: 3, floor: 9, ..good }),
        ];
        for (why, t) in bad {
            assert_eq!(transition_of_a_run(&t.encode(), 2), None, "{why}");
        }
        let mut nan = good;
        nan.z[1] = f32::NAN;
        assert_eq!(transition_of_a_run(&nan.encode(), 2), None, "NaN in z");
        let mut inf = good;
        inf.z_next[0] = f32::INFINITY;
        assert_eq!(transition_of_a_run(&inf.encode(), 2), None, "inf in z'");
        assert_eq!(transition_of_a_run(&good.encode()[..447], 2), None);
        assert_eq!(transition_of_a_run(&[], 2), None);
    }

    /// After the run's final state a peer putting states, broadcasts, commands or metrics
    /// without end (written, they are well-formed) no longer keeps a gateway from exiting;
    /// transitions sent again, weights and acknowledgements still do.
    #[test]
    fn after_the_final_state_only_what_can_still_matter_holds_the_end() {
        for t in Topic::ALL {
            assert!(traffic_for_the_end(t, false), "{t:?}");
        }
        let after: Vec<Topic> = Topic::ALL.into_iter().filter(|&t| traffic_for_the_end(t, true)).collect();
        assert_eq!(after, [Topic::Transition, Topic::Weights, Topic::Ack]);
    }

    /// A state of no seed family (with the shutdown flag, it ended a learner's deterministic
    /// order: it took the run for over and inserted incomplete steps) is refused.
    #[test]
    fn a_state_slice_of_no_seed_family_is_refused() {
        let state = |family| messages::UavState {
            tick: messages::Tick {
                protocol: messages::PROTOCOL_VERSION,
                family,
                flags: flags::SHUTDOWN,
                ..Default::default()
            },
            ..Default::default()
        };
        for family in [messages::FAMILY_TRAIN, messages::FAMILY_TEST] {
            let s = vec![state(family), state(family)];
            assert_eq!(states_of_a_run(&wire::encode_states(&s)), Some(s));
        }
        for family in [0, 3, 7, u32::MAX] {
            assert_eq!(states_of_a_run(&wire::encode_states(&[state(family)])), None, "{family}");
            let mixed = [state(messages::FAMILY_TRAIN), state(family)];
            assert_eq!(states_of_a_run(&wire::encode_states(&mixed)), None, "{family}");
        }
        assert_eq!(states_of_a_run(&[0; 81]), None);
    }
}
