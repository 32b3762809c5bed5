//! Both names of the Foxglove WebSocket protocol on one port. The `foxglove` crate's server
//! (0.30) accepts only `foxglove.sdk.v1`/`.v1.1`; Foxglove Studio 1.x and Lichtblick before late
//! 2025 offer only `foxglove.websocket.v1`, the same protocol under its old name. So the port a
//! person connects to is ours: each connection's opening HTTP request is read, an old-name-only
//! offer is renamed to `foxglove.sdk.v1` before it goes to the crate's server (on a loopback port
//! of its own), the answer's name is renamed back, and from then on the bytes pass through as
//! they are. `Sec-WebSocket-Accept` is computed from the key alone, so the renaming keeps the
//! handshake valid. Anything that is not such a request is answered 400 and closed, with a line
//! on stderr; the run goes on.

use std::net::SocketAddr;
use std::time::Duration;

use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::net::{TcpListener, TcpStream};

pub const OLD_NAME: &str = "foxglove.websocket.v1";
pub const NEW_NAME: &str = "foxglove.sdk.v1";
const NEW_NAMES: [&str; 2] = ["foxglove.sdk.v1", "foxglove.sdk.v1.1"];

/// The longest opening request taken (browsers send well under 2 KiB).
const MAX_HEAD: usize = 16 * 1024;
/// A client that has not sent its whole request by then is dropped.
const HEAD_TIMEOUT: Duration = Duration::from_secs(10);

/// An opening request, read and, if needed, renamed.
#[derive(Debug, PartialEq)]
pub struct Request {
    /// The bytes to send on to the server.
    pub head: Vec<u8>,
    /// The client offered only the old name: rename the answer's back to it.
    pub renamed: bool,
}

/// Read the header lines of an HTTP request head (up to and including the blank line).
fn header_lines(head: &str) -> impl Iterator<Item = (&str, &str)> {
    head.split("\r\n")
        .skip(1)
        .filter_map(|line| line.split_once(':').map(|(k, v)| (k.trim(), v.trim())))
}

/// Rename an old-name-only offer in a complete request head; refuse what is not a WebSocket
/// upgrade request.
pub fn rename_request(head: &[u8]) -> Result<Request, String> {
    let text = std::str::from_utf8(head)
        .map_err(|_| "sent bytes that are not an HTTP request (TLS to a ws:// address?)".to_string())?;
    let first = text.split("\r\n").next().unwrap_or_default();
    if !(first.starts_with("GET ") && first.ends_with(" HTTP/1.1")) {
        return Err(format!(
            "not an HTTP request for a WebSocket: {:?}",
            truncate(first)
        ));
    }
    let upgrade = header_lines(text)
        .any(|(k, v)| k.eq_ignore_ascii_case("upgrade") && v.eq_ignore_ascii_case("websocket"));
    if !upgrade {
        return Err("an HTTP request that does not ask for a WebSocket".to_string());
    }
    let offered: Vec<&str> = header_lines(text)
        .filter(|(k, _)| k.eq_ignore_ascii_case("sec-websocket-protocol"))
        .flat_map(|(_, v)| v.split(','))
        .map(str::trim)
        .collect();
    let has_new = offered.iter().any(|p| NEW_NAMES.contains(p));
    if has_new || !offered.contains(&OLD_NAME) {
        // The server answers an offer without a name it knows itself (400).
        return Ok(Request {
            head: head.to_vec(),
            renamed: false,
        });
    }
    let out = rename_in_protocol_header(text, OLD_NAME, NEW_NAME);
    Ok(Request {
        head: out.into_bytes(),
        renamed: true,
    })
}

/// The server's answer head with `foxglove.sdk.v1` named back `foxglove.websocket.v1`.
pub fn rename_response(head: &[u8]) -> Vec<u8> {
    match std::str::from_utf8(head) {
        Ok(text) => rename_in_protocol_header(text, NEW_NAME, OLD_NAME).into_bytes(),
        Err(_) => head.to_vec(),
    }
}

/// `text` (an HTTP head) with the name `from` replaced by `to` in its Sec-WebSocket-Protocol
/// header lines; every other line as it was.
fn rename_in_protocol_header(text: &str, from: &str, to: &str) -> String {
    let lines: Vec<String> = text
        .split("\r\n")
        .enumerate()
        .map(|(i, line)| match line.split_once(':') {
            Some((k, v)) if i > 0 && k.trim().eq_ignore_ascii_case("sec-websocket-protocol") => {
                let names: Vec<&str> = v
                    .split(',')
                    .map(str::trim)
                    .map(|p| if p == from { to } else { p })
                    .collect();
                format!("{k}: {}", names.join(", "))
            }
            _ => line.to_string(),
        })
        .collect();
    lines.join("\r\n")
}

fn truncate(s: &str) -> String {
    s.chars().take(60).collect()
}

/// Where the request head ends (after its blank line), if it has.
fn head_end(buf: &[u8]) -> Option<usize> {
    buf.windows(4).position(|w| w == b"\r\n\r\n").map(|i| i + 4)
}

/// Read a head (up to its blank line) and whatever came after it in the same reads.
async fn read_head(stream: &mut TcpStream) -> Result<(Vec<u8>, Vec<u8>), String> {
    let mut buf = Vec::with_capacity(2048);
    let mut chunk = [0u8; 4096];
    loop {
        if let Some(end) = head_end(&buf) {
            let rest = buf.split_off(end);
            return Ok((buf, rest));
        }
        if buf.len() > MAX_HEAD {
            return Err(format!("a request head longer than {MAX_HEAD} bytes"));
        }
        let n = stream.read(&mut chunk).await.map_err(|e| e.to_string())?;
        if n == 0 {
            return Err(if buf.is_empty() {
                "closed before sending anything".to_string()
            } else {
                "closed in the middle of its request".to_string()
            });
        }
        buf.extend_from_slice(&chunk[..n]);
    }
}

/// Accept connections on `listener` for as long as the runtime runs, each passed to `upstream`.
pub async fn serve(listener: TcpListener, upstream: SocketAddr) {
    loop {
        let Ok((client, peer)) = listener.accept().await else {
            // Out of file descriptors and the like: wait a moment rather than spin.
            tokio::time::sleep(Duration::from_millis(100)).await;
            continue;
        };
        tokio::spawn(async move {
            if let Err(why) = connection(client, upstream).await {
                eprintln!("live: a client at {peer} was disconnected: {why}");
            }
        });
    }
}

async fn connection(mut client: TcpStream, upstream: SocketAddr) -> Result<(), String> {
    let _ = client.set_nodelay(true);
    let (head, rest) = match tokio::time::timeout(HEAD_TIMEOUT, read_head(&mut client)).await {
        Ok(read) => read?,
        Err(_) => return Err(format!("no complete request within {} s", HEAD_TIMEOUT.as_secs())),
    };
    let request = match rename_request(&head) {
        Ok(r) => r,
        Err(why) => {
            let body = "laneplay serves the Foxglove WebSocket protocol here (foxglove.websocket.v1 or foxglove.sdk.v1)\n";
            let answer = format!(
                "HTTP/1.1 400 Bad Request\r\nContent-Type: text/plain\r\nContent-Length: {}\r\nConnection: close\r\n\r\n{body}",
                body.len()
            );
            let _ = client.write_all(answer.as_bytes()).await;
            return Err(why);
        }
    };
    let mut server = TcpStream::connect(upstream)
        .await
        .map_err(|e| format!("the live server's own port {upstream}: {e}"))?;
    let _ = server.set_nodelay(true);
    server.write_all(&request.head).await.map_err(|e| e.to_string())?;
    server.write_all(&rest).await.map_err(|e| e.to_string())?;
    let (answer, after) = read_head(&mut server).await?;
    let answer = if request.renamed {
        rename_response(&answer)
    } else {
        answer
    };
    client.write_all(&answer).await.map_err(|e| e.to_string())?;
    client.write_all(&after).await.map_err(|e| e.to_string())?;
    // Past the handshake the bytes are the protocol's; a client that leaves ends the copy.
    let _ = tokio::io::copy_bidirectional(&mut client, &mut server).await;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    const KEY: &str = "Sec-WebSocket-Key: dGhlIHNhbXBsZSBub25jZQ==\r\n";

    fn request(protocols: &str) -> Vec<u8> {
        format!(
            "GET / HTTP/1.1\r\nHost: 127.0.0.1\r\nUpgrade: websocket\r\nConnection: Upgrade\r\n{KEY}Sec-WebSocket-Protocol: {protocols}\r\n\r\n"
        )
        .into_bytes()
    }

    #[test]
    fn an_old_name_only_offer_is_renamed_and_its_answer_named_back() {
        let r = rename_request(&request("foxglove.websocket.v1")).unwrap();
        assert!(r.renamed);
        let text = String::from_utf8(r.head).unwrap();
        assert!(
            text.contains("Sec-WebSocket-Protocol: foxglove.sdk.v1\r\n"),
            "{text}"
        );
        assert!(text.contains(KEY) && text.ends_with("\r\n\r\n"), "{text}");
        let answer = b"HTTP/1.1 101 Switching Protocols\r\nsec-websocket-protocol: foxglove.sdk.v1\r\n\r\n";
        let back = String::from_utf8(rename_response(answer)).unwrap();
        assert_eq!(
            back,
            "HTTP/1.1 101 Switching Protocols\r\nsec-websocket-protocol: foxglove.websocket.v1\r\n\r\n"
        );
    }

    #[test]
    fn an_offer_with_a_new_name_goes_as_it_came() {
        for offer in [
            "foxglove.sdk.v1",
            "foxglove.websocket.v1, foxglove.sdk.v1",
            "foxglove.sdk.v1.1",
            "x",
        ] {
            let head = request(offer);
            assert_eq!(
                rename_request(&head),
                Ok(Request {
                    head: head.clone(),
                    renamed: false
                }),
                "{offer}"
            );
        }
    }

    #[test]
    fn what_is_not_a_websocket_request_is_refused() {
        for garbage in [
            &b"\x16\x03\x01\x02\x00\x01\x00\x01\xfc\x03\x03\r\n\r\n"[..],
            b"POST / HTTP/1.1\r\n\r\n",
            b"GET / HTTP/1.1\r\nHost: x\r\n\r\n",
            b"hello\r\n\r\n",
        ] {
            assert!(rename_request(garbage).is_err(), "{garbage:?}");
        }
    }
}
