//! Downloads honour `HF_ENDPOINT` and the token (`HF_TOKEN`, else the token file), as
//! `huggingface_hub` does. A one-shot HTTP server on localhost records the request the
//! download makes and answers 404. Its own test binary: it sets process-wide variables.

use std::io::{BufRead, BufReader, Write};
use std::net::TcpListener;
use std::sync::mpsc;

use nrvlm_nn::hub::{resolve, ModelSpec};

/// Serves one request: sends back its request line and headers (lower-cased), answers 404.
fn one_request_server() -> (String, mpsc::Receiver<Vec<String>>) {
    let listener = TcpListener::bind("127.0.0.1:0").unwrap();
    let url = format!("http://{}/", listener.local_addr().unwrap());
    let (tx, rx) = mpsc::channel();
    std::thread::spawn(move || {
        let (stream, _) = listener.accept().unwrap();
        let mut reader = BufReader::new(stream.try_clone().unwrap());
        let mut lines = Vec::new();
        loop {
            let mut line = String::new();
            if reader.read_line(&mut line).unwrap() == 0 || line.trim().is_empty() {
                break;
            }
            lines.push(line.trim().to_lowercase());
        }
        let mut stream = stream;
        let _ = stream.write_all(b"HTTP/1.1 404 Not Found\r\nContent-Length: 0\r\nConnection: close\r\n\r\n");
        tx.send(lines).unwrap();
    });
    (url, rx)
}

fn request_for(spec: &str) -> Vec<String> {
    let (url, rx) = one_request_server();
    std::env::set_var("HF_ENDPOINT", &url);
    let err = resolve(&ModelSpec::parse(spec).unwrap(), &["config.json"]).unwrap_err();
    assert!(err.to_string().contains("downloading config.json"), "{err}");
    rx.recv_timeout(std::time::Duration::from_secs(30))
        .expect("the download reached HF_ENDPOINT")
}

#[test]
fn downloads_use_hf_endpoint_and_the_token() {
    let home = tempfile::tempdir().unwrap();
    std::env::set_var("HF_HUB_CACHE", home.path().join("hub"));
    std::env::set_var("HF_HOME", home.path());
    std::env::remove_var("HF_HUB_OFFLINE");
    std::env::remove_var("HF_TOKEN_PATH");

    std::env::set_var("HF_TOKEN", "hf_from_env");
    let request = request_for("hub:org/name@v2");
    assert!(
        request[0].contains("/org/name/resolve/v2/config.json"),
        "{request:?}"
    );
    assert!(
        request.contains(&"authorization: bearer hf_from_env".to_string()),
        "{request:?}"
    );

    // Without HF_TOKEN, the file `huggingface-cli login` writes ($HF_HOME/token).
    std::env::remove_var("HF_TOKEN");
    std::fs::write(home.path().join("token"), "hf_from_file\n").unwrap();
    let request = request_for("hub:org/name");
    assert!(
        request.contains(&"authorization: bearer hf_from_file".to_string()),
        "{request:?}"
    );

    // HF_TOKEN_PATH names another file; with no token at all, no header.
    let elsewhere = home.path().join("elsewhere");
    std::fs::write(&elsewhere, "hf_from_path").unwrap();
    std::env::set_var("HF_TOKEN_PATH", &elsewhere);
    let request = request_for("hub:org/name");
    assert!(
        request.contains(&"authorization: bearer hf_from_path".to_string()),
        "{request:?}"
    );
    std::env::set_var("HF_TOKEN_PATH", home.path().join("missing"));
    let request = request_for("hub:org/name");
    assert!(
        !request.iter().any(|h| h.starts_with("authorization:")),
        "{request:?}"
    );
}
