//! The byte layout of the messages on the network (Zenoh payloads), written field by field
//! in little-endian order. It is the `#[repr(C)]` layout of the types on a little-endian
//! 64-bit machine (the same offsets, padding fields written as zeros), so a reader can map
//! it onto a C struct; PROTOCOL.md gives every offset. Decoding checks the length and the
//! protocol version before anything else.

use crate::types::*;

/// A payload that cannot be decoded.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum WireError {
    /// Not the record's size (or a multiple of it, for states).
    #[error("{what}: {found} bytes, expected {expected}")]
    Length {
        /// The record (its type name).
        what: &'static str,
        /// Bytes received.
        found: usize,
        /// Bytes expected: one record (for a weights blob, at least its header).
        expected: usize,
    },
    /// A record of another protocol version (which record, the versions).
    #[error("{0}: {1}")]
    Protocol(&'static str, ProtocolMismatch),
    /// A count the record implies does not fit in a `usize` (which record, which count).
    #[error("{0}: {1} overflows")]
    Overflow(&'static str, &'static str),
}

/// Appends little-endian fields.
#[derive(Debug, Default)]
pub struct Writer(pub Vec<u8>);

impl Writer {
    fn u32(&mut self, v: u32) {
        self.0.extend_from_slice(&v.to_le_bytes());
    }
    fn u64(&mut self, v: u64) {
        self.0.extend_from_slice(&v.to_le_bytes());
    }
    fn f32(&mut self, v: f32) {
        self.0.extend_from_slice(&v.to_le_bytes());
    }
    fn f64(&mut self, v: f64) {
        self.0.extend_from_slice(&v.to_le_bytes());
    }
}

/// Reads little-endian fields from a slice whose length was checked.
pub struct Reader<'a>(&'a [u8]);

impl Reader<'_> {
    fn take<const N: usize>(&mut self) -> [u8; N] {
        let (head, rest) = self.0.split_at(N);
        self.0 = rest;
        head.try_into().expect("length checked by the caller")
    }
    fn u32(&mut self) -> u32 {
        u32::from_le_bytes(self.take())
    }
    fn u64(&mut self) -> u64 {
        u64::from_le_bytes(self.take())
    }
    fn f32(&mut self) -> f32 {
        f32::from_le_bytes(self.take())
    }
    fn f64(&mut self) -> f64 {
        f64::from_le_bytes(self.take())
    }
}

/// A message with a fixed wire size.
pub trait Wire: Sized {
    /// The iceoryx2 type name (`flock.UavState.v1`), for errors.
    const NAME: &'static str;
    /// Encoded size, bytes (PROTOCOL.md).
    const SIZE: usize;
    /// Writes the fields in order.
    fn put(&self, w: &mut Writer);
    /// Reads the fields in order from [`Wire::SIZE`] bytes.
    fn get(r: &mut Reader) -> Self;
    /// The protocol version the message carries.
    fn protocol(&self) -> u32;

    /// The record's payload, [`Wire::SIZE`] bytes.
    fn encode(&self) -> Vec<u8> {
        let mut w = Writer(Vec::with_capacity(Self::SIZE));
        self.put(&mut w);
        w.0
    }

    /// Checks the length, then the protocol version.
    fn decode(bytes: &[u8]) -> Result<Self, WireError> {
        if bytes.len() != Self::SIZE {
            return Err(WireError::Length { what: Self::NAME, found: bytes.len(), expected: Self::SIZE });
        }
        let m = Self::get(&mut Reader(bytes));
        let found = m.protocol();
        if found != PROTOCOL_VERSION {
            return Err(WireError::Protocol(Self::NAME, ProtocolMismatch { found, expected: PROTOCOL_VERSION }));
        }
        Ok(m)
    }
}

fn put_tick(w: &mut Writer, t: &Tick) {
    w.u32(t.protocol);
    w.u32(t.family);
    w.u64(t.seed);
    w.u64(t.episode);
    w.u32(t.step);
    w.u32(t.flags);
}

fn get_tick(r: &mut Reader) -> Tick {
    Tick { protocol: r.u32(), family: r.u32(), seed: r.u64(), episode: r.u64(), step: r.u32(), flags: r.u32() }
}

impl Wire for UavState {
    const NAME: &'static str = "flock.UavState.v1";
    const SIZE: usize = 80;
    fn put(&self, w: &mut Writer) {
        put_tick(w, &self.tick);
        w.u32(self.uav);
        w.u32(0);
        for v in [self.x, self.y, self.psi, self.phi, self.airspeed] {
            w.f64(v);
        }
    }
    fn get(r: &mut Reader) -> Self {
        let tick = get_tick(r);
        let uav = r.u32();
        let _pad = r.u32();
        UavState { tick, uav, _pad: 0, x: r.f64(), y: r.f64(), psi: r.f64(), phi: r.f64(), airspeed: r.f64() }
    }
    fn protocol(&self) -> u32 {
        self.tick.protocol
    }
}

impl Wire for LeaderBroadcast {
    const NAME: &'static str = "flock.LeaderBroadcast.v1";
    const SIZE: usize = 72;
    fn put(&self, w: &mut Writer) {
        put_tick(w, &self.tick);
        for v in [self.x, self.y, self.psi, self.phi, self.setpoint] {
            w.f64(v);
        }
    }
    fn get(r: &mut Reader) -> Self {
        let tick = get_tick(r);
        LeaderBroadcast { tick, x: r.f64(), y: r.f64(), psi: r.f64(), phi: r.f64(), setpoint: r.f64() }
    }
    fn protocol(&self) -> u32 {
        self.tick.protocol
    }
}

impl Wire for RollCommand {
    const NAME: &'static str = "flock.RollCommand.v1";
    const SIZE: usize = 64;
    fn put(&self, w: &mut Writer) {
        put_tick(w, &self.tick);
        w.u32(self.uav);
        w.u32(0);
        w.f64(self.setpoint);
        w.f64(self.action);
        w.u64(self.weights_version);
    }
    fn get(r: &mut Reader) -> Self {
        let tick = get_tick(r);
        let uav = r.u32();
        let _pad = r.u32();
        RollCommand { tick, uav, _pad: 0, setpoint: r.f64(), action: r.f64(), weights_version: r.u64() }
    }
    fn protocol(&self) -> u32 {
        self.tick.protocol
    }
}

impl Wire for TransitionMsg {
    const NAME: &'static str = "flock.Transition.v3";
    const SIZE: usize = 448;
    fn put(&self, w: &mut Writer) {
        put_tick(w, &self.tick);
        w.u32(self.follower);
        w.u32(self.inputs);
        self.z.iter().for_each(|v| w.f32(*v));
        w.f32(self.action);
        w.f32(self.reward);
        self.z_next.iter().for_each(|v| w.f32(*v));
        w.u64(self.weights_version);
        w.u64(self.sender);
        w.u64(self.seq);
        w.u64(self.floor);
    }
    fn get(r: &mut Reader) -> Self {
        let tick = get_tick(r);
        let follower = r.u32();
        let inputs = r.u32();
        let z = std::array::from_fn(|_| r.f32());
        let (action, reward) = (r.f32(), r.f32());
        let z_next = std::array::from_fn(|_| r.f32());
        let weights_version = r.u64();
        let (sender, seq, floor) = (r.u64(), r.u64(), r.u64());
        TransitionMsg { tick, follower, inputs, z, action, reward, z_next, weights_version, sender, seq, floor }
    }
    fn protocol(&self) -> u32 {
        self.tick.protocol
    }
}

/// A `[DurableAck]` slice: the records one after the other.
pub fn encode_acks(acks: &[DurableAck]) -> Vec<u8> {
    acks.iter().flat_map(|a| a.encode()).collect()
}

/// The records of [`encode_acks`]; a length that is not a multiple of the record's, or a
/// record of another protocol, is refused.
pub fn decode_acks(bytes: &[u8]) -> Result<Vec<DurableAck>, WireError> {
    if bytes.is_empty() || !bytes.len().is_multiple_of(DurableAck::SIZE) {
        return Err(WireError::Length { what: DurableAck::NAME, found: bytes.len(), expected: DurableAck::SIZE });
    }
    bytes.chunks_exact(DurableAck::SIZE).map(DurableAck::decode).collect()
}

impl Wire for DurableAck {
    const NAME: &'static str = "flock.DurableAck.v1";
    const SIZE: usize = 48;
    fn put(&self, w: &mut Writer) {
        w.u32(self.protocol);
        w.u32(self.follower);
        for v in [self.sender, self.durable, self.taken, self.expected, self.gap] {
            w.u64(v);
        }
    }
    fn get(r: &mut Reader) -> Self {
        let (protocol, follower) = (r.u32(), r.u32());
        let (sender, durable, taken, expected, gap) = (r.u64(), r.u64(), r.u64(), r.u64(), r.u64());
        DurableAck { protocol, follower, sender, durable, taken, expected, gap }
    }
    fn protocol(&self) -> u32 {
        self.protocol
    }
}

impl Wire for WeightsHeader {
    const NAME: &'static str = "flock.WeightsHeader.v2";
    const SIZE: usize = 72;
    fn put(&self, w: &mut Writer) {
        w.u32(self.protocol);
        w.u32(self.layers);
        w.u64(self.version);
        w.u64(self.layout_hash);
        w.f64(self.sigma);
        self.sizes.iter().for_each(|v| w.u32(*v));
        w.u32(self.hidden);
        w.u32(self.output);
    }
    fn get(r: &mut Reader) -> Self {
        let (protocol, layers) = (r.u32(), r.u32());
        let (version, layout_hash, sigma) = (r.u64(), r.u64(), r.f64());
        let sizes = std::array::from_fn(|_| r.u32());
        let (hidden, output) = (r.u32(), r.u32());
        WeightsHeader { protocol, layers, version, layout_hash, sigma, sizes, hidden, output }
    }
    fn protocol(&self) -> u32 {
        self.protocol
    }
}

impl Wire for LearnerMetricsMsg {
    const NAME: &'static str = "flock.LearnerMetrics.v1";
    const SIZE: usize = 112;
    fn put(&self, w: &mut Writer) {
        w.u32(self.protocol);
        w.u32(0);
        w.u64(self.episode);
        w.u32(self.step);
        w.u32(self.follower);
        for v in [
            self.updates,
            self.transitions,
            self.episodes,
            self.weights_version,
            self.policy_lag,
            self.rejected,
            self.actor_buffer,
            self.critic_buffer,
        ] {
            w.u64(v);
        }
        w.f64(self.td_variance);
        for v in [self.actor_loss, self.critic_loss, self.td_abs_mean, self.episode_g] {
            w.f32(v);
        }
    }
    fn get(r: &mut Reader) -> Self {
        let protocol = r.u32();
        let _pad = r.u32();
        LearnerMetricsMsg {
            protocol,
            _pad: 0,
            episode: r.u64(),
            step: r.u32(),
            follower: r.u32(),
            updates: r.u64(),
            transitions: r.u64(),
            episodes: r.u64(),
            weights_version: r.u64(),
            policy_lag: r.u64(),
            rejected: r.u64(),
            actor_buffer: r.u64(),
            critic_buffer: r.u64(),
            td_variance: r.f64(),
            actor_loss: r.f32(),
            critic_loss: r.f32(),
            td_abs_mean: r.f32(),
            episode_g: r.f32(),
        }
    }
    fn protocol(&self) -> u32 {
        self.protocol
    }
}

/// Every UAV's state of one tick: the states one after another.
pub fn encode_states(states: &[UavState]) -> Vec<u8> {
    let mut w = Writer(Vec::with_capacity(states.len() * UavState::SIZE));
    states.iter().for_each(|s| s.put(&mut w));
    w.0
}

/// Refuses a payload that is empty or not a whole number of states.
pub fn decode_states(bytes: &[u8]) -> Result<Vec<UavState>, WireError> {
    if bytes.is_empty() || !bytes.len().is_multiple_of(UavState::SIZE) {
        return Err(WireError::Length { what: "[flock.UavState.v1]", found: bytes.len(), expected: UavState::SIZE });
    }
    bytes.chunks(UavState::SIZE).map(UavState::decode).collect()
}

/// A weights blob: the 72-byte header, then the parameters as little-endian f32.
pub fn encode_weights(h: &WeightsHeader, params: &[f32]) -> Vec<u8> {
    let mut w = Writer(Vec::with_capacity(WeightsHeader::SIZE + 4 * params.len()));
    h.put(&mut w);
    params.iter().for_each(|v| w.f32(*v));
    w.0
}

/// The parameters of the actor a header's layer widths describe (`layers` 2-8 of them:
/// weight and bias of each layer), None if the count overflows a `usize` (or `layers` is
/// out of range). Widths near u32::MAX would wrap an unchecked count, to 0 for
/// `[2^32-1, 2^32-1, 1]`, and a 72-byte blob would pass for that network.
pub fn weights_param_count(h: &WeightsHeader) -> Option<usize> {
    let sizes = h.sizes.get(..h.layers as usize).filter(|s| s.len() >= 2)?;
    sizes.windows(2).try_fold(0usize, |sum, w| {
        let (inputs, outputs) = (w[0] as usize, w[1] as usize);
        outputs.checked_mul(inputs.checked_add(1)?)?.checked_add(sum)
    })
}

/// Header and parameters of a weights blob; refuses a length that is not the header plus
/// 4 bytes per parameter, and a header whose layer widths (`layers` 2-8 of them) imply a
/// parameter count that overflows (see [`weights_param_count`]).
pub fn decode_weights(bytes: &[u8]) -> Result<(WeightsHeader, Vec<f32>), WireError> {
    if bytes.len() < WeightsHeader::SIZE || !(bytes.len() - WeightsHeader::SIZE).is_multiple_of(4) {
        let expected = WeightsHeader::SIZE;
        return Err(WireError::Length {
            what: "weights blob (header + 4 bytes per parameter)",
            found: bytes.len(),
            expected,
        });
    }
    let h = WeightsHeader::decode(&bytes[..WeightsHeader::SIZE])?;
    if (2..=MAX_LAYER_WIDTHS).contains(&(h.layers as usize)) && weights_param_count(&h).is_none() {
        return Err(WireError::Overflow(WeightsHeader::NAME, "the parameter count of its layer widths"));
    }
    let params =
        bytes[WeightsHeader::SIZE..].chunks_exact(4).map(|c| f32::from_le_bytes(c.try_into().unwrap())).collect();
    Ok((h, params))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The wire bytes are the in-memory bytes of the #[repr(C)] struct (this machine is
    /// little-endian): what PROTOCOL.md promises.
    fn raw<T: Copy>(v: &T) -> Vec<u8> {
        let p = v as *const T as *const u8;
        // SAFETY: reading size_of::<T>() bytes of a live value; the types have explicit
        // padding fields, so every byte is initialised.
        unsafe { std::slice::from_raw_parts(p, std::mem::size_of::<T>()) }.to_vec()
    }

    fn tick() -> Tick {
        Tick { protocol: PROTOCOL_VERSION, family: FAMILY_TRAIN, seed: 7, episode: 3, step: 29, flags: 8 }
    }

    #[test]
    #[cfg(target_endian = "little")]
    fn the_wire_layout_is_the_repr_c_layout() {
        let s = UavState { tick: tick(), uav: 2, _pad: 0, x: 1.5, y: -2.0, psi: 0.3, phi: -0.1, airspeed: 10.2 };
        assert_eq!(s.encode(), raw(&s));
        let b = LeaderBroadcast { tick: tick(), x: 1.0, y: 2.0, psi: 3.0, phi: 4.0, setpoint: 0.5 };
        assert_eq!(b.encode(), raw(&b));
        let c = RollCommand { tick: tick(), uav: 3, _pad: 0, setpoint: 0.2, action: -0.1, weights_version: 8 };
        assert_eq!(c.encode(), raw(&c));
        assert_eq!(RollCommand::decode(&c.encode()).unwrap(), c);
        let mut t = TransitionMsg {
            tick: tick(),
            follower: 4,
            action: 0.25,
            reward: -3.5,
            weights_version: 99,
            sender: 0xfeed,
            seq: 12,
            floor: 10,
            ..Default::default()
        };
        let wide: Vec<f64> = (0..26).map(|i| i as f64 * 0.5).collect();
        let next: Vec<f64> = wide.iter().map(|v| -v).collect();
        t.set_observations(&wide, &next);
        assert_eq!(t.observation().unwrap().len(), 26);
        assert_eq!(t.next_observation().unwrap()[25], -12.5);
        assert_eq!(t.encode(), raw(&t));
        let a = DurableAck {
            protocol: PROTOCOL_VERSION,
            follower: 2,
            sender: 0xfeed,
            durable: 3,
            taken: 4,
            expected: 5,
            gap: 1,
        };
        assert_eq!(a.encode(), raw(&a));
        assert_eq!(DurableAck::decode(&a.encode()).unwrap(), a);
        let mut sizes = [0; MAX_LAYER_WIDTHS];
        sizes[..3].copy_from_slice(&[6, 32, 1]);
        let h = WeightsHeader {
            protocol: PROTOCOL_VERSION,
            layers: 3,
            version: 5,
            layout_hash: 0xabc,
            sigma: 0.2,
            sizes,
            hidden: 1,
            output: 1,
        };
        assert_eq!(h.encode(), raw(&h));
        let m = LearnerMetricsMsg {
            protocol: PROTOCOL_VERSION,
            episode: 4,
            step: 29,
            follower: 1,
            updates: 10,
            td_variance: 0.5,
            episode_g: -2.0,
            ..Default::default()
        };
        assert_eq!(m.encode(), raw(&m));
        assert_eq!(std::mem::size_of::<LearnerMetricsMsg>(), LearnerMetricsMsg::SIZE);
    }

    #[test]
    fn messages_round_trip_and_bad_bytes_are_refused() {
        let t = TransitionMsg { tick: tick(), follower: 1, action: 0.5, ..Default::default() };
        assert_eq!(TransitionMsg::decode(&t.encode()), Ok(t));
        assert!(matches!(TransitionMsg::decode(&t.encode()[..50]), Err(WireError::Length { found: 50, .. })));
        let mut other = t;
        other.tick.protocol = 9;
        let e = TransitionMsg::decode(&other.encode()).unwrap_err();
        assert!(e.to_string().contains("protocol version 9"), "{e}");
        let states = vec![
            UavState { tick: tick(), uav: 0, ..Default::default() },
            UavState { tick: tick(), uav: 1, ..Default::default() },
        ];
        assert_eq!(decode_states(&encode_states(&states)), Ok(states));
        assert!(decode_states(&[0; 81]).is_err());
        let h =
            WeightsHeader { protocol: PROTOCOL_VERSION, version: 5, layout_hash: 1, sigma: 0.2, ..Default::default() };
        let (h2, p) = decode_weights(&encode_weights(&h, &[1.0, -2.5])).unwrap();
        assert_eq!((h2, p), (h, vec![1.0, -2.5]));
        assert!(decode_weights(&[0; 33]).is_err());
    }

    /// Layer widths from the network multiply: a count that overflows is refused, not wrapped
    /// (`[2^32-1, 2^32-1, 1]` wraps an unchecked count to exactly 0 parameters).
    #[test]
    fn a_weights_header_whose_parameter_count_overflows_is_refused() {
        let mut sizes = [0; MAX_LAYER_WIDTHS];
        sizes[..3].copy_from_slice(&[6, 32, 1]);
        let h = WeightsHeader { protocol: PROTOCOL_VERSION, layers: 3, sizes, ..Default::default() };
        assert_eq!(weights_param_count(&h), Some(6 * 32 + 32 + 32 + 1));
        let params = vec![0.5; 257];
        assert_eq!(decode_weights(&encode_weights(&h, &params)), Ok((h, params)));
        sizes[..3].copy_from_slice(&[u32::MAX, u32::MAX, 1]);
        let wide = WeightsHeader { sizes, ..h };
        let unchecked: usize =
            sizes[..3].windows(2).map(|w| (w[1] as usize).wrapping_mul(w[0] as usize + 1)).fold(0, usize::wrapping_add);
        assert_eq!(unchecked, 0, "the count an unchecked sum gives");
        assert_eq!(weights_param_count(&wide), None);
        let e = decode_weights(&encode_weights(&wide, &[])).unwrap_err();
        assert!(matches!(e, WireError::Overflow(..)), "{e}");
        // With its layout hash (anyone can compute it) a follower took that header's shape,
        // and a blob of no parameters passed `num_params` for it: `spec_of` refuses it too.
        let spec = nn::MlpSpec {
            sizes: vec![u32::MAX as usize, u32::MAX as usize, 1],
            ..nn::MlpSpec::cacla(6, nn::Activation::Tanh)
        };
        let hashed = crate::weights::header(&spec, 1, 0.1);
        assert!(crate::weights::spec_of(&hashed).unwrap_err().contains("overflows"));
        assert!(matches!(decode_weights(&hashed.encode()), Err(WireError::Overflow(..))));
        let max = WeightsHeader { layers: 8, sizes: [u32::MAX; MAX_LAYER_WIDTHS], ..h };
        assert!(matches!(decode_weights(&encode_weights(&max, &[1.0])), Err(WireError::Overflow(..))));
        // One layer of 2^32-1 x 2^32-1 fits in a 64-bit count: no overflow, only a length the
        // follower refuses.
        let one = WeightsHeader { layers: 2, sizes: [u32::MAX; MAX_LAYER_WIDTHS], ..h };
        assert_eq!(weights_param_count(&one), Some(((1usize << 32) - 1) << 32));
        assert!(decode_weights(&encode_weights(&one, &[])).is_ok());
        // Layers out of range describe no network: no count, decoded as before.
        for layers in [0, 1, 9, u32::MAX] {
            let odd = WeightsHeader { layers, sizes: [u32::MAX; MAX_LAYER_WIDTHS], ..h };
            assert_eq!(weights_param_count(&odd), None);
            assert!(decode_weights(&encode_weights(&odd, &[])).is_ok());
        }
    }
}
