//! The live view against a client in this process (tungstenite's): what it is sent, what
//! a client that stopped reading loses, and garbage, all counted exactly.

use crate::{Frame, LiveOptions, RecordConfig, Recorder, UavFrame};
use std::net::TcpStream;
use std::time::Duration;
use tungstenite::client::ClientRequestBuilder;
use tungstenite::{Message, WebSocket};

fn frame(step: u32) -> Frame {
    let uavs = (0..3)
        .map(|id| UavFrame {
            id,
            x_m: step as f64,
            y_m: id as f64 * 50.0,
            psi_rad: 0.1,
            phi_rad: 0.0,
            setpoint_rad: 0.0,
            airspeed_m_s: 10.0,
            station: None,
        })
        .collect();
    Frame { episode: 0, step, uavs, separation: None }
}

fn connect(addr: std::net::SocketAddr) -> WebSocket<TcpStream> {
    let stream = TcpStream::connect(addr).unwrap();
    let req =
        ClientRequestBuilder::new(format!("ws://{addr}").parse().unwrap()).with_sub_protocol("foxglove.websocket.v1");
    tungstenite::client(req, stream).unwrap().0
}

/// Reads serverInfo and the advertisement, subscribes to every channel; returns how many.
fn subscribe_all(ws: &mut WebSocket<TcpStream>) -> usize {
    let info: serde_json::Value = serde_json::from_str(ws.read().unwrap().to_text().unwrap()).unwrap();
    assert_eq!(info["op"], "serverInfo");
    let ad: serde_json::Value = serde_json::from_str(ws.read().unwrap().to_text().unwrap()).unwrap();
    assert_eq!(ad["op"], "advertise");
    let channels = ad["channels"].as_array().unwrap();
    for c in channels {
        let enc = c["schemaEncoding"].as_str().unwrap();
        assert!(enc == "protobuf" || enc == "jsonschema", "{c}");
    }
    let subs: Vec<_> =
        channels.iter().enumerate().map(|(i, c)| serde_json::json!({"id": i, "channelId": c["id"]})).collect();
    ws.send(Message::text(serde_json::json!({"op": "subscribe", "subscriptions": subs}).to_string())).unwrap();
    channels.len()
}

#[test]
fn every_message_is_sent_or_dropped_and_garbage_is_counted_by_kind() {
    let dir = std::env::temp_dir().join(format!("recording-live-counts-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let cfg = RecordConfig { control_period_s: 1.0, d1_m: 40.0, d2_m: 65.0, d_safe_m: None };
    let mut rec = Recorder::create(&dir.join("r.mcap"), cfg).unwrap();
    let addr = rec.serve(&LiveOptions { addr: "127.0.0.1:0".parse().unwrap(), backlog: 64 }).unwrap();
    let channels = rec.declare(3, &[]);
    // A reader, which also sends garbage of every kind (1, 2, 3, 4 and 5 of them).
    let mut reader = connect(addr);
    assert_eq!(subscribe_all(&mut reader), channels);
    reader.send(Message::text("this is not JSON")).unwrap();
    for _ in 0..2 {
        reader.send(Message::text(r#"{"op":"noSuchOp"}"#)).unwrap();
    }
    for _ in 0..3 {
        reader.send(Message::binary(vec![0xEE, 1, 2, 3])).unwrap();
    }
    let unknown = serde_json::json!({"op": "subscribe", "subscriptions": [
        {"id": 900, "channelId": 424242}, {"id": 901, "channelId": 424243},
        {"id": 902, "channelId": 424244}, {"id": 903, "channelId": 424245}]});
    reader.send(Message::text(unknown.to_string())).unwrap();
    for _ in 0..5 {
        reader.send(Message::text(r#"{"op":"unsubscribe","subscriptionIds":[77777]}"#)).unwrap();
    }
    // A client that subscribes and never reads again.
    let mut stalled = connect(addr);
    subscribe_all(&mut stalled);
    assert!(rec.wait_for_viewers(2 * channels, Duration::from_secs(10)));
    let reading = std::thread::spawn(move || {
        let mut data = 0u64;
        while let Ok(m) = reader.read() {
            if let Message::Binary(b) = m {
                assert_eq!(b[0], 0x01);
                data += 1;
            }
        }
        data
    });
    // Enough to fill the stalled client's socket buffers and its queue many times over.
    let frames = 3000;
    for step in 0..frames {
        rec.frame(&frame(step)).unwrap();
    }
    let s = rec.finish().unwrap();
    let got = reading.join().unwrap();
    drop(stalled);
    let l = s.live.unwrap();
    let logged: u64 = s.messages.values().sum();
    assert_eq!(l.connections, 2, "{l:?}");
    assert_eq!(l.subscriptions, 2 * channels as u64, "{l:?}");
    assert_eq!(l.messages_to_clients, 2 * logged, "{l:?}");
    assert_eq!(l.sent + l.dropped, l.messages_to_clients, "{l:?}");
    // What the reader lost, the rest is the stalled client's.
    let reader_dropped = logged - got;
    assert!(l.dropped - reader_dropped > 0 && l.dropped_max_client >= l.dropped - reader_dropped, "{l:?}");
    let g = l.garbage;
    assert_eq!((g.not_json, g.unknown_op, g.unknown_binary_opcode, g.malformed), (1, 2, 3, 5), "{l:?}");
    assert_eq!(l.unknown_channel_subscriptions, 4, "{l:?}");
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn a_client_without_foxglove_s_subprotocol_is_refused_and_counted() {
    let dir = std::env::temp_dir().join(format!("recording-live-refused-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let cfg = RecordConfig { control_period_s: 1.0, d1_m: 40.0, d2_m: 65.0, d_safe_m: None };
    let mut rec = Recorder::create(&dir.join("r.mcap"), cfg).unwrap();
    let addr = rec.serve(&LiveOptions { addr: "127.0.0.1:0".parse().unwrap(), backlog: 16 }).unwrap();
    let stream = TcpStream::connect(addr).unwrap();
    assert!(tungstenite::client(format!("ws://{addr}"), stream).is_err());
    let s = rec.finish().unwrap().live.unwrap();
    assert_eq!((s.connections, s.refused), (0, 1), "{s:?}");
    std::fs::remove_dir_all(&dir).unwrap();
}
