//! The committed `openapi/openapi.json` is the generated one (`UPDATE_OPENAPI=1 cargo test`
//! rewrites it), and the running service serves the same document.

use std::path::Path;

#[test]
fn the_committed_openapi_document_is_current() {
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_pdc-gains")).arg("openapi").output().unwrap();
    assert!(out.status.success());
    let generated = String::from_utf8(out.stdout).unwrap();
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("openapi/openapi.json");
    if std::env::var_os("UPDATE_OPENAPI").is_some() {
        std::fs::create_dir_all(path.parent().unwrap()).unwrap();
        std::fs::write(&path, &generated).unwrap();
    }
    let committed = std::fs::read_to_string(&path).unwrap_or_default();
    assert!(
        committed == generated,
        "openapi/openapi.json is stale: run UPDATE_OPENAPI=1 cargo test --test api openapi"
    );
    let doc: serde_json::Value = serde_json::from_str(&generated).unwrap();
    for path in [
        "/v1/gain-tables",
        "/v1/gain-tables/{id}",
        "/v1/certifications",
        "/v1/profiles/{name}",
        "/.well-known/jwks.json",
        "/v1/keys/{kid}.pem",
    ] {
        assert!(doc["paths"].get(path).is_some(), "{path} is documented");
    }
    // Every body goes through one extractor (src/http/extract.rs), which answers a late body 408,
    // one over the limit 413 and one that is not JSON 415: each operation with a body says so.
    let mut with_body = 0;
    for (path, operations) in doc["paths"].as_object().unwrap() {
        for (method, operation) in operations.as_object().unwrap() {
            if operation.get("requestBody").is_none() {
                continue;
            }
            with_body += 1;
            for status in ["400", "408", "413", "415"] {
                assert!(
                    operation["responses"].get(status).is_some(),
                    "{method} {path} takes a body but does not document {status}"
                );
            }
        }
    }
    assert!(with_body >= 6, "only {with_body} operations with a body");
}
