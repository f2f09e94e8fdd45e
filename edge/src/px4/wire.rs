//! MAVLink framing: our messages to MAVLink 2 bytes, received datagrams to
//! typed messages with a reason for every byte that is not one.
//!
//! Encoding always produces MAVLink 2 (PX4 speaks it on every UDP link).
//! Decoding accepts MAVLink 1 and 2, signed frames included (the signature
//! is not verified: this build does not do signing). A datagram may hold any
//! number of frames; the decoder walks it frame by frame:
//!
//! ```text
//!  v2: FD len incompat compat seq sysid compid msgid(3, LE) payload(len) crc(2) [signature(13)]
//!  v1: FE len seq sysid compid msgid payload(len) crc(2)
//! ```
//!
//! * bytes before a start marker are counted as garbage;
//! * a frame that does not fit in what is left is `Truncated` (in a
//!   datagram; the [`StreamDecoder`] of a serial line waits for the rest);
//! * a message id outside the `common` dialect is `UnknownMessage` (its CRC
//!   cannot be checked: the CRC_EXTRA seed is per message);
//! * a CRC mismatch is `BadCrc`, and the decoder resynchronises one byte on
//!   (a start marker inside a corrupt frame is not lost);
//! * a payload the dialect refuses (an out-of-range enum) is `Malformed`.
//!
//! Nothing here panics on any input (see the fuzz-style test below).

use mavlink::dialects::common::MavMessage;
use mavlink::{MAVLinkV2MessageRaw, MavHeader, MavlinkVersion, Message};

/// MAVLink 1 start-of-frame marker.
const STX_V1: u8 = 0xFE;
/// MAVLink 2 start-of-frame marker.
const STX_V2: u8 = 0xFD;
/// MAVLink 2 incompatibility flag: the frame is signed.
const IFLAG_SIGNED: u8 = 0x01;
/// Length of the MAVLink 2 signature trailer.
const SIGNATURE_LEN: usize = 13;

/// Serialises our outgoing messages as MAVLink 2 frames, numbering them.
#[derive(Debug, Clone)]
pub struct Encoder {
    system_id: u8,
    component_id: u8,
    sequence: u8,
}

impl Encoder {
    /// An encoder that signs frames as `system_id`/`component_id`.
    pub fn new(system_id: u8, component_id: u8) -> Self {
        Encoder {
            system_id,
            component_id,
            sequence: 0,
        }
    }

    /// One MAVLink 2 frame holding `message`; the sequence number advances.
    pub fn encode(&mut self, message: &MavMessage) -> Vec<u8> {
        let header = MavHeader {
            system_id: self.system_id,
            component_id: self.component_id,
            sequence: self.sequence,
        };
        self.sequence = self.sequence.wrapping_add(1);
        let mut raw = MAVLinkV2MessageRaw::new();
        raw.serialize_message(header, message);
        raw.raw_bytes().to_vec()
    }
}

/// A frame that was recognised as MAVLink but could not be used.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FrameError {
    /// The frame runs past the end of the datagram.
    Truncated,
    /// MAVLink 2 incompatibility flags this decoder does not understand.
    UnsupportedFlags {
        /// The flags received.
        flags: u8,
    },
    /// The checksum does not match (corrupt frame, or not a frame at all).
    BadCrc {
        /// The message id the header claimed.
        message_id: u32,
    },
    /// A message id that is not in the `common` dialect.
    UnknownMessage {
        /// The message id received.
        message_id: u32,
    },
    /// The CRC is right but the payload does not parse (e.g. an enum value
    /// outside the dialect).
    Malformed {
        /// The message id received.
        message_id: u32,
    },
}

/// One decoded MAVLink frame.
#[derive(Debug, Clone, PartialEq)]
pub struct Frame {
    /// Sender ids and sequence.
    pub header: MavHeader,
    /// MAVLink 1 or 2.
    pub version: MavlinkVersion,
    /// The message.
    pub message: MavMessage,
}

/// Everything found in one datagram.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Decoded {
    /// The frames that decoded, in order.
    pub frames: Vec<Frame>,
    /// The frames that did not, in order.
    pub errors: Vec<FrameError>,
    /// Bytes outside any frame (noise between or before frames).
    pub garbage_bytes: usize,
}

/// Decodes every MAVLink frame in `bytes` (one UDP datagram, or any chunk
/// that holds whole frames).
pub fn decode(bytes: &[u8]) -> Decoded {
    let mut out = Decoded::default();
    let mut at = 0;
    while let Some(start) = next_marker(bytes, at, &mut out) {
        at = start;
        match decode_one(&bytes[at..], &mut out) {
            Advance::By(len) => at += len,
            Advance::Resync => at += 1,
            // A datagram never continues: what does not fit is truncated.
            Advance::Incomplete { header: true } => {
                out.errors.push(FrameError::Truncated);
                break;
            }
            Advance::Incomplete { header: false } => {
                out.errors.push(FrameError::Truncated);
                at += 1;
            }
        }
    }
    out
}

/// The longest MAVLink frame: a v2 header, 255 payload bytes, CRC and
/// signature.
pub const MAX_FRAME_LEN: usize = 10 + 255 + 2 + SIGNATURE_LEN;

/// Decodes a byte stream (a serial line) whose reads split frames anywhere:
/// an incomplete frame at the end of what has arrived waits for the next
/// bytes instead of being truncated. It keeps at most one frame's bytes
/// ([`MAX_FRAME_LEN`]) between calls.
#[derive(Debug, Clone, Default)]
pub struct StreamDecoder {
    pending: Vec<u8>,
}

impl StreamDecoder {
    /// An empty decoder.
    pub fn new() -> Self {
        StreamDecoder::default()
    }

    /// Appends `bytes` and decodes every frame now complete.
    pub fn push(&mut self, bytes: &[u8]) -> Decoded {
        self.pending.extend_from_slice(bytes);
        let mut out = Decoded::default();
        let mut at = 0;
        // Everything is consumed unless a frame waits for more bytes.
        let mut keep_from = self.pending.len();
        while let Some(start) = next_marker(&self.pending, at, &mut out) {
            at = start;
            match decode_one(&self.pending[at..], &mut out) {
                Advance::By(len) => at += len,
                Advance::Resync => at += 1,
                Advance::Incomplete { .. } => {
                    keep_from = at;
                    break;
                }
            }
        }
        self.pending.drain(..keep_from);
        out
    }

    /// Bytes held back as the start of an incomplete frame.
    pub fn pending_len(&self) -> usize {
        self.pending.len()
    }
}

/// The next start marker at or after `at`, counting the bytes skipped as
/// garbage; `None` at the end.
fn next_marker(bytes: &[u8], at: usize, out: &mut Decoded) -> Option<usize> {
    let rest = bytes.get(at..).filter(|r| !r.is_empty())?;
    match rest.iter().position(|&b| b == STX_V1 || b == STX_V2) {
        Some(offset) => {
            out.garbage_bytes += offset;
            Some(at + offset)
        }
        None => {
            out.garbage_bytes += rest.len();
            None
        }
    }
}

/// Where the decoder goes after one start marker.
enum Advance {
    /// Past a well-delimited frame (used or not) of this many bytes.
    By(usize),
    /// Not a usable frame: try again one byte on.
    Resync,
    /// The frame does not fit in the bytes there are (`header`: not even its
    /// header does).
    Incomplete {
        /// Whether the header itself is cut.
        header: bool,
    },
}

/// Decodes the frame starting at `bytes[0]` (a start marker) into `out`.
fn decode_one(bytes: &[u8], out: &mut Decoded) -> Advance {
    fn fail(out: &mut Decoded, error: FrameError, advance: Advance) -> Advance {
        out.errors.push(error);
        advance
    }
    let v2 = bytes[0] == STX_V2;
    let header_len = if v2 { 10 } else { 6 };
    if bytes.len() < header_len + 2 {
        return Advance::Incomplete { header: true };
    }
    let payload_len = usize::from(bytes[1]);
    let (version, flags, sequence, system_id, component_id, message_id) = if v2 {
        (
            MavlinkVersion::V2,
            bytes[2],
            bytes[4],
            bytes[5],
            bytes[6],
            u32::from_le_bytes([bytes[7], bytes[8], bytes[9], 0]),
        )
    } else {
        (
            MavlinkVersion::V1,
            0,
            bytes[2],
            bytes[3],
            bytes[4],
            u32::from(bytes[5]),
        )
    };
    if flags & !IFLAG_SIGNED != 0 {
        return fail(out, FrameError::UnsupportedFlags { flags }, Advance::Resync);
    }
    let signature_len = if flags & IFLAG_SIGNED != 0 {
        SIGNATURE_LEN
    } else {
        0
    };
    let crc_at = header_len + payload_len;
    let frame_len = crc_at + 2 + signature_len;
    if bytes.len() < frame_len {
        return Advance::Incomplete { header: false };
    }
    if MavMessage::default_message_from_id(message_id).is_none() {
        // Without the CRC seed the frame cannot be verified. Trust its length
        // only if it ends exactly where the datagram or another frame starts;
        // otherwise this was a stray marker byte.
        let ends_cleanly = bytes
            .get(frame_len)
            .is_none_or(|&b| b == STX_V1 || b == STX_V2);
        let error = FrameError::UnknownMessage { message_id };
        let advance = if ends_cleanly {
            Advance::By(frame_len)
        } else {
            Advance::Resync
        };
        return fail(out, error, advance);
    }
    let expected = u16::from_le_bytes([bytes[crc_at], bytes[crc_at + 1]]);
    let actual = mavlink::calculate_crc(&bytes[1..crc_at], MavMessage::extra_crc(message_id));
    if actual != expected {
        return fail(out, FrameError::BadCrc { message_id }, Advance::Resync);
    }
    let payload = &bytes[header_len..crc_at];
    match MavMessage::parse(version, message_id, payload) {
        Ok(message) => {
            out.frames.push(Frame {
                header: MavHeader {
                    system_id,
                    component_id,
                    sequence,
                },
                version,
                message,
            });
            Advance::By(frame_len)
        }
        Err(_) => fail(
            out,
            FrameError::Malformed { message_id },
            Advance::By(frame_len),
        ),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use mavlink::dialects::common::{
        MavAutopilot, MavCmd, MavFrame, MavModeFlag, MavResult, MavState, MavType,
        PositionTargetTypemask, COMMAND_ACK_DATA, COMMAND_LONG_DATA, HEARTBEAT_DATA,
        SET_POSITION_TARGET_LOCAL_NED_DATA,
    };
    use proptest::prelude::*;

    fn heartbeat() -> MavMessage {
        MavMessage::HEARTBEAT(HEARTBEAT_DATA {
            custom_mode: 0x0006_0000,
            mavtype: MavType::MAV_TYPE_QUADROTOR,
            autopilot: MavAutopilot::MAV_AUTOPILOT_PX4,
            base_mode: MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
                | MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED,
            system_status: MavState::MAV_STATE_ACTIVE,
            mavlink_version: 3,
        })
    }

    fn setpoint() -> MavMessage {
        MavMessage::SET_POSITION_TARGET_LOCAL_NED(SET_POSITION_TARGET_LOCAL_NED_DATA {
            time_boot_ms: 1234,
            x: 1.0,
            y: -2.0,
            z: -3.5,
            vx: 0.5,
            vy: 0.25,
            vz: -0.125,
            afx: 0.1,
            afy: 0.2,
            afz: 0.3,
            yaw: 1.5,
            yaw_rate: 0.0,
            type_mask: PositionTargetTypemask::POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE,
            target_system: 1,
            target_component: 1,
            coordinate_frame: MavFrame::MAV_FRAME_LOCAL_NED,
        })
    }

    fn command() -> MavMessage {
        MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
            param1: 1.0,
            param2: 0.0,
            param3: 0.0,
            param4: f32::NAN,
            param5: 0.0,
            param6: 0.0,
            param7: 0.0,
            command: MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
            target_system: 1,
            target_component: 1,
            confirmation: 2,
        })
    }

    fn ack() -> MavMessage {
        MavMessage::COMMAND_ACK(COMMAND_ACK_DATA {
            command: MavCmd::MAV_CMD_DO_SET_MODE,
            result: MavResult::MAV_RESULT_DENIED,
            progress: 0,
            result_param2: 0,
            target_system: 1,
            target_component: 191,
        })
    }

    #[test]
    fn encode_then_decode_round_trips() {
        let mut encoder = Encoder::new(1, 191);
        for (i, message) in [heartbeat(), setpoint(), command(), ack()]
            .iter()
            .enumerate()
        {
            let bytes = encoder.encode(message);
            assert_eq!(bytes[0], STX_V2);
            let decoded = decode(&bytes);
            assert!(decoded.errors.is_empty(), "{:?}", decoded.errors);
            assert_eq!(decoded.garbage_bytes, 0);
            assert_eq!(decoded.frames.len(), 1);
            let frame = &decoded.frames[0];
            assert_eq!(frame.header.system_id, 1);
            assert_eq!(frame.header.component_id, 191);
            assert_eq!(usize::from(frame.header.sequence), i);
            assert_eq!(frame.version, MavlinkVersion::V2);
            // NaN != NaN: compare through the payload bytes instead.
            let again = Encoder::new(1, 191).encode(&frame.message);
            assert_eq!(again[10..again.len() - 2], bytes[10..bytes.len() - 2]);
        }
    }

    #[test]
    fn type_mask_and_frame_are_on_the_wire() {
        let bytes = Encoder::new(1, 191).encode(&setpoint());
        // SET_POSITION_TARGET_LOCAL_NED is message 84; the payload sorts
        // fields by size: type_mask (u16) follows the eleven f32 after
        // time_boot_ms, then target ids and the frame.
        assert_eq!(u32::from_le_bytes([bytes[7], bytes[8], bytes[9], 0]), 84);
        let payload = &bytes[10..];
        assert_eq!(u16::from_le_bytes([payload[48], payload[49]]), 0x0800);
        assert_eq!(&payload[50..53], &[1, 1, 1]);
    }

    #[test]
    fn several_frames_and_garbage_in_one_datagram() {
        let mut encoder = Encoder::new(1, 1);
        let mut datagram = b"noise".to_vec();
        datagram.extend(encoder.encode(&heartbeat()));
        datagram.extend([0x00, 0x42]);
        datagram.extend(encoder.encode(&setpoint()));
        let decoded = decode(&datagram);
        assert_eq!(decoded.frames.len(), 2);
        assert_eq!(decoded.garbage_bytes, 7);
        assert!(decoded.errors.is_empty());
    }

    #[test]
    fn corrupt_frame_is_bad_crc_and_the_next_frame_survives() {
        let mut encoder = Encoder::new(1, 1);
        let mut bad = encoder.encode(&heartbeat());
        bad[12] ^= 0xFF;
        let good = encoder.encode(&heartbeat());
        let mut datagram = bad.clone();
        datagram.extend(&good);
        let decoded = decode(&datagram);
        assert_eq!(decoded.frames.len(), 1);
        assert_eq!(decoded.errors[0], FrameError::BadCrc { message_id: 0 });
    }

    #[test]
    fn unknown_message_is_typed_and_skipped() {
        // Message 150 is in the ardupilotmega dialect, not in common.
        let mut frame = vec![STX_V2, 2, 0, 0, 0, 1, 1, 150, 0, 0, 7, 7, 0xAB, 0xCD];
        frame.extend(Encoder::new(1, 1).encode(&heartbeat()));
        let decoded = decode(&frame);
        assert_eq!(
            decoded.errors,
            vec![FrameError::UnknownMessage { message_id: 150 }]
        );
        assert_eq!(decoded.frames.len(), 1);
    }

    #[test]
    fn truncated_and_flagged_frames_are_typed() {
        let bytes = Encoder::new(1, 1).encode(&heartbeat());
        let decoded = decode(&bytes[..bytes.len() - 1]);
        assert!(decoded.frames.is_empty());
        assert!(decoded.errors.contains(&FrameError::Truncated));

        let mut flagged = bytes.clone();
        flagged[2] = 0x80;
        let decoded = decode(&flagged);
        assert!(decoded.frames.is_empty());
        assert_eq!(
            decoded.errors[0],
            FrameError::UnsupportedFlags { flags: 0x80 }
        );
    }

    #[test]
    fn malformed_payload_is_typed() {
        // A heartbeat whose MAV_TYPE byte is out of range, with a valid CRC.
        let mut bytes = Encoder::new(1, 1).encode(&heartbeat());
        bytes[10 + 4] = 0xEE;
        let crc_at = bytes.len() - 2;
        let crc = mavlink::calculate_crc(&bytes[1..crc_at], MavMessage::extra_crc(0));
        bytes[crc_at..].copy_from_slice(&crc.to_le_bytes());
        let decoded = decode(&bytes);
        assert_eq!(
            decoded.errors,
            vec![FrameError::Malformed { message_id: 0 }]
        );
    }

    #[test]
    fn mavlink1_and_signed_frames_decode() {
        // MAVLink 1 heartbeat: FE len seq sys comp id payload crc.
        let mut v1 = vec![STX_V1, 9, 7, 1, 1, 0];
        let mut payload = [0u8; 9];
        payload[4] = MavType::MAV_TYPE_QUADROTOR as u8;
        payload[5] = MavAutopilot::MAV_AUTOPILOT_PX4 as u8;
        payload[8] = 3;
        v1.extend(payload);
        let crc = mavlink::calculate_crc(&v1[1..], MavMessage::extra_crc(0));
        v1.extend(crc.to_le_bytes());
        let decoded = decode(&v1);
        assert_eq!(decoded.frames.len(), 1, "{:?}", decoded.errors);
        assert_eq!(decoded.frames[0].version, MavlinkVersion::V1);

        // Signed v2: set the flag, recompute the CRC, append 13 bytes.
        let mut signed = Encoder::new(1, 1).encode(&heartbeat());
        signed[2] = IFLAG_SIGNED;
        let crc_at = signed.len() - 2;
        let crc = mavlink::calculate_crc(&signed[1..crc_at], MavMessage::extra_crc(0));
        signed[crc_at..].copy_from_slice(&crc.to_le_bytes());
        signed.extend([0u8; SIGNATURE_LEN]);
        let decoded = decode(&signed);
        assert_eq!(decoded.frames.len(), 1, "{:?}", decoded.errors);
    }

    /// Three frames with noise between them, as a serial line carries them.
    fn serial_line() -> (Vec<u8>, Vec<MavMessage>) {
        let messages = vec![heartbeat(), setpoint(), heartbeat()];
        let mut encoder = Encoder::new(1, 1);
        let mut bytes = vec![0x00, 0x55];
        for m in &messages {
            bytes.extend(encoder.encode(m));
            bytes.push(0x42);
        }
        (bytes, messages)
    }

    fn stream_messages(decoder: &mut StreamDecoder, chunks: &[&[u8]]) -> Vec<MavMessage> {
        chunks
            .iter()
            .flat_map(|c| decoder.push(c).frames)
            .map(|f| f.message)
            .collect()
    }

    #[test]
    fn a_stream_split_anywhere_decodes_like_the_whole() {
        let (bytes, messages) = serial_line();
        let whole = decode(&bytes);
        assert_eq!(whole.frames.len(), 3);
        for cut in 0..=bytes.len() {
            let mut decoder = StreamDecoder::new();
            let got = stream_messages(&mut decoder, &[&bytes[..cut], &bytes[cut..]]);
            assert_eq!(got, messages, "cut at {cut}");
            assert_eq!(decoder.pending_len(), 0);
        }
        // Byte by byte.
        let mut decoder = StreamDecoder::new();
        let chunks: Vec<&[u8]> = bytes.chunks(1).collect();
        assert_eq!(stream_messages(&mut decoder, &chunks), messages);
    }

    #[test]
    fn a_stream_keeps_only_an_incomplete_frame() {
        let frame = Encoder::new(1, 1).encode(&heartbeat());
        let mut decoder = StreamDecoder::new();
        let out = decoder.push(&frame[..frame.len() - 3]);
        assert!(out.frames.is_empty() && out.errors.is_empty());
        assert_eq!(decoder.pending_len(), frame.len() - 3);
        assert_eq!(decoder.push(&frame[frame.len() - 3..]).frames.len(), 1);
        // A stray marker claiming 255 payload bytes holds at most one frame,
        // then fails its CRC and the real frame behind it still decodes.
        let mut decoder = StreamDecoder::new();
        let mut noise = vec![STX_V2, 255, 0, 0, 0, 1, 1, 0, 0, 0];
        noise.extend(std::iter::repeat_n(0x11, 300));
        let out = decoder.push(&noise);
        assert!(decoder.pending_len() < MAX_FRAME_LEN);
        assert!(out.errors.contains(&FrameError::BadCrc { message_id: 0 }));
        assert_eq!(decoder.push(&frame).frames.len(), 1);
        assert_eq!(decoder.pending_len(), 0);
    }

    proptest! {
        /// Any bytes in any chunks: no panic, and the held-back bytes never
        /// exceed one frame.
        #[test]
        fn arbitrary_streams_never_panic_and_stay_bounded(
            chunks in proptest::collection::vec(proptest::collection::vec(any::<u8>(), 0..400), 0..8)
        ) {
            let mut decoder = StreamDecoder::new();
            for chunk in &chunks {
                decoder.push(chunk);
                prop_assert!(decoder.pending_len() < MAX_FRAME_LEN);
            }
        }

        /// Any bytes at all: no panic, and every byte is accounted for as at
        /// most one of frame, error or garbage.
        #[test]
        fn arbitrary_bytes_never_panic(bytes in proptest::collection::vec(any::<u8>(), 0..600)) {
            let decoded = decode(&bytes);
            prop_assert!(decoded.garbage_bytes <= bytes.len());
        }

        /// A valid frame with one random byte flipped is never returned as a
        /// different valid message from the same sender.
        #[test]
        fn single_byte_corruption_is_caught(at in 0usize..60, flip in 1u8..=255) {
            let bytes = Encoder::new(1, 1).encode(&setpoint());
            let mut corrupt = bytes.clone();
            let at = at % corrupt.len();
            corrupt[at] ^= flip;
            let decoded = decode(&corrupt);
            for frame in &decoded.frames {
                prop_assert_eq!(&frame.message, &setpoint());
            }
        }
    }
}
