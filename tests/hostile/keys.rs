//! Hostile clients: keys. A deleted or renamed key file or keys directory once made the next start
//! generate a new key without a word, so every stored table failed verification against the JWKS;
//! a key file or token at 0644 was accepted. Now such a start refuses, naming the kid, the path and
//! the fix, and writes no key; `--allow-insecure-permissions` accepts loose modes with a warning.
//!
//! One data directory holding one stored table is made once (one synthesis) and copied per test.

use crate::common::fixture;
use crate::common::server::{Builder, Exited, Server};
use serde_json::Value;
use std::os::unix::fs::PermissionsExt;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::OnceLock;
use std::time::Duration;

/// A refused start must end well within this (it needs no synthesis, only a few file reads). Any
/// start is bounded by the harness (`server::START_BOUND`, 30 s), so a regression that hangs fails
/// instead of blocking the suite.
const REFUSAL_BOUND: Duration = Duration::from_secs(10);

/// A data directory whose store holds one table signed by `keys/key-0001.pem`.
struct Template {
    dir: tempfile::TempDir,
    kid: String,
    id: String,
}

/// Made once per test binary; kept in cargo's per-target tmp directory (a static is never
/// dropped, so it stays there until `cargo clean`, a few hundred kilobytes).
fn template() -> &'static Template {
    static TEMPLATE: OnceLock<Template> = OnceLock::new();
    TEMPLATE.get_or_init(|| {
        let dir = tempfile::tempdir_in(env!("CARGO_TARGET_TMPDIR")).unwrap();
        let server = Server::start(dir.path(), &[]);
        let body = std::fs::read_to_string(fixture("paper-feasible/request.json")).unwrap();
        let response = server.post("/v1/gain-tables", &body);
        assert_eq!(response.status().as_u16(), 201);
        let doc: Value = response.json().unwrap();
        assert!(server.stop().success());
        let kid = doc["table"]["provenance"]["key_id"].as_str().unwrap().to_string();
        Template { dir, kid, id: doc["id"].as_str().unwrap().to_string() }
    })
}

/// A private copy of the template, modes preserved.
fn copy_of_template() -> tempfile::TempDir {
    let copy = tempfile::tempdir().unwrap();
    copy_dir(template().dir.path(), copy.path());
    copy
}

fn copy_dir(from: &Path, to: &Path) {
    std::fs::create_dir_all(to).unwrap();
    for entry in std::fs::read_dir(from).unwrap() {
        let entry = entry.unwrap();
        let target = to.join(entry.file_name());
        if entry.file_type().unwrap().is_dir() {
            copy_dir(&entry.path(), &target);
        } else {
            std::fs::copy(entry.path(), &target).unwrap();
        }
    }
    std::fs::set_permissions(to, std::fs::metadata(from).unwrap().permissions()).unwrap();
}

fn chmod(path: &Path, mode: u32) {
    std::fs::set_permissions(path, std::fs::Permissions::from_mode(mode)).unwrap();
}

fn mode(path: &Path) -> u32 {
    std::fs::metadata(path).unwrap().permissions().mode() & 0o777
}

/// The files in `DATA/keys` (sorted names), to show a refused start wrote no key.
fn key_files(data_dir: &Path) -> Vec<PathBuf> {
    let Ok(entries) = std::fs::read_dir(data_dir.join("keys")) else { return Vec::new() };
    let mut names: Vec<PathBuf> = entries.map(|e| PathBuf::from(e.unwrap().file_name())).collect();
    names.sort();
    names
}

/// `serve` on 127.0.0.1:0 with these flags, the operator's switch for loose modes not inherited.
fn service(data_dir: &Path, extra: &[&str]) -> Builder {
    Server::builder(data_dir).args(extra).without_env("PDC_GAINS_ALLOW_INSECURE_PERMISSIONS")
}

/// Starts `serve` and waits (bounded) for it to listen or to exit, keeping its log.
fn start(data_dir: &Path, extra: &[&str]) -> Result<Server, Exited> {
    service(data_dir, extra).try_start()
}

/// Asserts the start is refused promptly with a failure status; returns its log.
fn refused(data_dir: &Path, extra: &[&str]) -> String {
    let Exited { status, log, after } = service(data_dir, extra).start_expecting_failure();
    assert!(!status.success(), "a refused start exits non-zero:\n{log}");
    assert!(after < REFUSAL_BOUND, "refused after {after:?}, bound {REFUSAL_BOUND:?}");
    log
}

/// Asserts the service starts and serves the template's table; returns its log.
fn serves_the_table(data_dir: &Path, extra: &[&str]) -> String {
    let server = service(data_dir, extra).start();
    let base = &server.base;
    let client = reqwest::blocking::Client::builder().timeout(Duration::from_secs(10)).build().unwrap();
    let response = client.get(format!("{base}/v1/gain-tables/{}", template().id)).send().unwrap();
    assert_eq!(response.status().as_u16(), 200);
    let jwks: Value = client.get(format!("{base}/.well-known/jwks.json")).send().unwrap().json().unwrap();
    assert!(
        jwks["keys"].as_array().unwrap().iter().any(|k| k["kid"] == template().kid.as_str()),
        "the table's key is served: {jwks}"
    );
    server.startup_log()
}

/// `pdc-gains keys ARGS --data-dir DIR`: (success, stdout, stderr).
fn keys_cli(args: &[&str], data_dir: &Path) -> (bool, String, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_pdc-gains"))
        .arg("keys")
        .args(args)
        .arg("--data-dir")
        .arg(data_dir)
        .env("NO_COLOR", "1")
        .env("RUST_LOG", "info")
        .env_remove("PDC_GAINS_ALLOW_INSECURE_PERMISSIONS")
        .output()
        .unwrap();
    let text = |b: Vec<u8>| String::from_utf8(b).unwrap();
    (out.status.success(), text(out.stdout), text(out.stderr))
}

#[test]
fn a_removed_key_file_refuses_the_start_naming_kid_and_path() {
    let data = copy_of_template();
    serves_the_table(data.path(), &[]);
    std::fs::remove_file(data.path().join("keys/key-0001.pem")).unwrap();
    let log = refused(data.path(), &[]);
    assert!(log.contains(&template().kid), "names the kid:\n{log}");
    assert!(log.contains(&data.path().join("keys").display().to_string()), "names the path:\n{log}");
    assert_eq!(key_files(data.path()), [] as [PathBuf; 0], "no key file appears");
}

#[test]
fn a_renamed_keys_directory_refuses_the_start() {
    let data = copy_of_template();
    std::fs::rename(data.path().join("keys"), data.path().join("keys.old")).unwrap();
    let log = refused(data.path(), &[]);
    assert!(log.contains(&template().kid), "names the kid:\n{log}");
    assert!(log.contains(&data.path().join("keys").display().to_string()), "names the path:\n{log}");
    assert!(!data.path().join("keys").exists(), "no keys directory, no key appears");
    std::fs::rename(data.path().join("keys.old"), data.path().join("keys")).unwrap();
    serves_the_table(data.path(), &[]);
}

#[test]
fn a_rotated_keyring_missing_its_old_key_names_that_kid() {
    let data = copy_of_template();
    let (ok, new_kid, stderr) = keys_cli(&["rotate"], data.path());
    assert!(ok, "{stderr}");
    let new_kid = new_kid.trim();
    std::fs::remove_file(data.path().join("keys/key-0001.pem")).unwrap();
    let log = refused(data.path(), &[]);
    assert!(log.contains(&template().kid), "names the lost kid:\n{log}");
    assert!(!log.contains(new_kid), "names only the lost kid:\n{log}");
    assert_eq!(key_files(data.path()), [PathBuf::from("key-0002.pem")], "no key replaces the lost one");
}

#[test]
fn a_key_file_others_may_read_refuses_the_start_unless_allowed() {
    let data = copy_of_template();
    let key = data.path().join("keys/key-0001.pem");
    assert_eq!(mode(&key), 0o600);
    chmod(&key, 0o644);
    let log = refused(data.path(), &[]);
    assert!(log.contains(&format!("{} has mode 0644", key.display())), "names file and mode:\n{log}");
    assert!(log.contains(&format!("chmod 600 {}", key.display())), "says the fix:\n{log}");
    let log = serves_the_table(data.path(), &["--allow-insecure-permissions"]);
    let warning = log.lines().find(|l| l.contains("WARN") && l.contains(&key.display().to_string()));
    assert!(warning.is_some(), "one warning names the file:\n{log}");
    assert_eq!(mode(&key), 0o644, "the operator's mode is left alone");

    chmod(&key, 0o600);
    let keys_dir = data.path().join("keys");
    chmod(&keys_dir, 0o777);
    let log = refused(data.path(), &[]);
    assert!(log.contains(&format!("chmod go-w {}", keys_dir.display())), "a writable keys dir:\n{log}");
    chmod(&keys_dir, 0o755);
    serves_the_table(data.path(), &[]);
}

#[test]
fn a_token_group_may_read_refuses_the_start_unless_allowed() {
    let data = copy_of_template();
    let token = data.path().join("api-token");
    assert_eq!(mode(&token), 0o600);
    chmod(&token, 0o640);
    let log = refused(data.path(), &[]);
    assert!(log.contains(&format!("{} has mode 0640", token.display())), "names file and mode:\n{log}");
    assert!(log.contains(&format!("chmod 600 {}", token.display())), "says the fix:\n{log}");
    let log = serves_the_table(data.path(), &["--allow-insecure-permissions"]);
    assert!(log.lines().any(|l| l.contains("WARN") && l.contains(&token.display().to_string())), "{log}");

    // `--api-token-file` is held to the same rule (a fresh data dir: nothing to synthesize).
    let fresh = tempfile::tempdir().unwrap();
    let file = fresh.path().join("token");
    std::fs::write(&file, "0123456789abcdef0123456789abcdef").unwrap();
    chmod(&file, 0o644);
    let flag = ["--api-token-file", file.to_str().unwrap()];
    let data_dir = fresh.path().join("data");
    let log = refused(&data_dir, &flag);
    assert!(log.contains(&format!("{} has mode 0644", file.display())), "{log}");
    chmod(&file, 0o400);
    assert!(start(&data_dir, &flag).is_ok());
}

#[test]
fn a_deleted_token_is_generated_again_with_a_warning_while_tables_exist() {
    let data = copy_of_template();
    let token = data.path().join("api-token");
    let old = std::fs::read_to_string(&token).unwrap();
    std::fs::remove_file(&token).unwrap();
    let log = serves_the_table(data.path(), &[]);
    assert!(
        log.lines()
            .any(|l| l.contains("WARN") && l.contains("API token was missing") && l.contains("generated")),
        "the new token is announced loudly:\n{log}"
    );
    assert!(!log.contains("API tokens loaded"), "a token made now is not said to be loaded:\n{log}");
    assert!(log.contains("signing key loaded"), "the key was there:\n{log}");
    assert_eq!(mode(&token), 0o600);
    assert_ne!(std::fs::read_to_string(&token).unwrap(), old);
}

/// The lines of a start's log that say what it did with its signing key or API token.
fn key_and_token_lines(log: &str) -> Vec<&str> {
    log.lines().filter(|l| l.contains("signing key ") || l.contains("API token")).collect()
}

#[test]
fn start_up_says_whether_it_generated_or_loaded_the_key_and_the_token() {
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("data");
    let said = |extra: &[&str]| service(&data, extra).start().startup_log();
    let first = said(&[]);
    let lines = key_and_token_lines(&first);
    assert!(lines.iter().any(|l| l.contains("signing key generated kid=")), "first start:\n{first}");
    assert!(lines.iter().any(|l| l.contains("API token generated")), "first start:\n{first}");
    assert!(lines.iter().all(|l| !l.contains("loaded")), "nothing was there to load:\n{first}");

    let again = said(&[]);
    let lines = key_and_token_lines(&again);
    assert!(lines.iter().any(|l| l.contains("signing key loaded kid=")), "restart:\n{again}");
    assert!(lines.iter().any(|l| l.contains("API tokens loaded")), "restart:\n{again}");
    assert!(!again.contains("generated"), "nothing is made on a restart:\n{again}");

    let token = dir.path().join("token");
    let flags = token_file(&token, &format!("alice {TOKEN}\n"));
    let flags: Vec<&str> = flags.iter().map(String::as_str).collect();
    let given = said(&flags);
    assert!(given.contains("API tokens loaded") && !given.contains("generated"), "a token file:\n{given}");
}

#[test]
fn keys_rotate_refuses_a_key_file_others_may_read() {
    let data = tempfile::tempdir().unwrap();
    let (ok, _, stderr) = keys_cli(&["rotate"], data.path());
    assert!(ok, "{stderr}");
    assert_eq!(mode(&data.path().join("keys")), 0o700);
    let key = data.path().join("keys/key-0001.pem");
    chmod(&key, 0o644);
    let (ok, _, stderr) = keys_cli(&["rotate"], data.path());
    assert!(!ok && stderr.contains(&format!("chmod 600 {}", key.display())), "{stderr}");
    assert!(!data.path().join("keys/key-0002.pem").exists());
    let (ok, _, stderr) = keys_cli(&["rotate", "--allow-insecure-permissions"], data.path());
    assert!(ok && stderr.contains("WARN"), "{stderr}");
    let (ok, jwks, stderr) = keys_cli(&["jwks"], data.path());
    assert!(ok, "{stderr}");
    let jwks: Value = serde_json::from_str(&jwks).unwrap();
    assert_eq!(jwks["keys"].as_array().unwrap().len(), 2);
}

/// Writes a token file (mode 0600) and returns the flag pair that names it.
fn token_file(path: &Path, text: &str) -> [String; 2] {
    std::fs::write(path, text).unwrap();
    chmod(path, 0o600);
    ["--api-token-file".to_string(), path.display().to_string()]
}

/// The status of a write with this token: 401 when it does not authenticate, 422 when it does
/// (the body `{}` is no specification, so nothing is synthesized).
fn write_status(base: &str, token: &str) -> u16 {
    let client = reqwest::blocking::Client::builder().timeout(Duration::from_secs(10)).build().unwrap();
    let response = client
        .post(format!("{base}/v1/gain-tables"))
        .bearer_auth(token)
        .header("content-type", "application/json")
        .body("{}")
        .send()
        .unwrap();
    response.status().as_u16()
}

const TOKEN: &str = "0123456789abcdef0123456789abcdef";

#[test]
fn a_token_file_saved_with_a_byte_order_mark_authenticates_its_token() {
    let dir = tempfile::tempdir().unwrap();
    let flags = token_file(&dir.path().join("token"), &format!("\u{feff}{TOKEN}\r\n"));
    let flags: Vec<&str> = flags.iter().map(String::as_str).collect();
    let server = service(&dir.path().join("data"), &flags).start();
    assert_eq!(write_status(&server.base, TOKEN), 422, "the token after the BOM authenticates");
}

#[test]
fn a_token_file_with_a_token_no_bearer_header_can_carry_refuses_the_start_naming_file_and_line() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("token");
    for (text, found) in [
        (format!("# writers\nalice {TOKEN}\u{e9}\n"), "a non-ASCII character (U+00E9)"),
        (format!("# writers\nalice {TOKEN}\u{1}x\n"), "a control character (U+0001)"),
        (format!("# writers\nalice \u{feff}{TOKEN}\n"), "a byte order mark (U+FEFF)"),
    ] {
        let flags = token_file(&path, &text);
        let flags: Vec<&str> = flags.iter().map(String::as_str).collect();
        let log = refused(&dir.path().join("data"), &flags);
        let named = format!("API token file {}: line 2", path.display());
        assert!(log.contains(&named) && log.contains(found), "names file, line and character:\n{log}");
        assert!(!log.contains(TOKEN), "the token is not logged:\n{log}");
    }
}

#[test]
fn sighup_keeps_the_tokens_in_force_when_the_new_file_has_a_token_that_cannot_authenticate() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("token");
    let flags = token_file(&path, &format!("alice {TOKEN}\n"));
    let flags: Vec<&str> = flags.iter().map(String::as_str).collect();
    let server = service(&dir.path().join("data"), &flags).start();
    assert_eq!(write_status(&server.base, TOKEN), 422);
    let new = "abcdefabcdefabcdef\u{e9}";
    token_file(&path, &format!("# rotated\nalice {TOKEN}\nbob {new}\n"));
    server.hangup();
    let line =
        server.wait_for_log("SIGHUP", Duration::from_secs(10)).expect("the reload is logged within 10 s");
    assert!(line.contains("ERROR") && line.contains("not reloaded") && line.contains("line 3"), "{line}");
    assert_eq!(write_status(&server.base, TOKEN), 422, "the tokens in force stay");
}

#[test]
fn two_first_starts_at_once_on_one_data_dir_share_one_key() {
    for round in 0..8 {
        let dir = tempfile::tempdir().unwrap();
        let data = dir.path().join("data");
        let starts: Vec<_> = (0..2)
            .map(|_| {
                let data = data.clone();
                std::thread::spawn(move || start(&data, &[]))
            })
            .collect();
        let starts: Vec<Result<Server, Exited>> = starts.into_iter().map(|s| s.join().unwrap()).collect();
        let mut kids = Vec::new();
        let mut generated = 0;
        for started in &starts {
            match started {
                Ok(server) => {
                    let log = server.startup_log();
                    let said = log.lines().find(|l| l.contains("signing key ") && l.contains("kid="));
                    generated += said.is_some_and(|l| l.contains("signing key generated")) as usize;
                    let kid = said.map(|l| {
                        l.split("kid=")
                            .nth(1)
                            .unwrap_or_default()
                            .split_whitespace()
                            .next()
                            .unwrap_or_default()
                            .to_string()
                    });
                    kids.push(kid.unwrap_or_else(|| panic!("round {round}: the kid is logged:\n{log}")));
                }
                Err(Exited { log, .. }) => {
                    assert!(!log.contains("No such file or directory"), "round {round}: misleading:\n{log}");
                    assert!(log.contains("in use by another process"), "round {round}: says why:\n{log}");
                }
            }
        }
        assert_eq!(key_files(&data), [PathBuf::from("key-0001.pem")], "round {round}: one key");
        assert_eq!(mode(&data.join("keys/key-0001.pem")), 0o600);
        assert_eq!(mode(&data.join("api-token")), 0o600);
        assert!(kids.windows(2).all(|w| w[0] == w[1]), "round {round}: one signing key: {kids:?}");
        assert!(!kids.is_empty(), "round {round}: at least one start listens");
        assert_eq!(generated, 1, "round {round}: one start generated the key, the other loaded it");
    }
}

#[test]
fn rotations_and_a_first_start_at_once_take_turns() {
    for round in 0..8 {
        let dir = tempfile::tempdir().unwrap();
        let data = dir.path().join("data");
        std::fs::create_dir(&data).unwrap();
        let starting = {
            let data = data.clone();
            std::thread::spawn(move || start(&data, &[]))
        };
        let rotations: Vec<_> = (0..4)
            .map(|_| {
                let data = data.clone();
                std::thread::spawn(move || keys_cli(&["rotate"], &data))
            })
            .collect();
        for rotation in rotations {
            let (rotated, _kid, stderr) = rotation.join().unwrap();
            assert!(rotated, "round {round}: every rotation succeeds:\n{stderr}");
        }
        match &starting.join().unwrap() {
            Ok(server) => {
                let log = server.startup_log();
                assert!(!log.contains("No such file"), "round {round}:\n{log}");
            }
            Err(Exited { log, .. }) => panic!("round {round}: the start exited:\n{log}"),
        }
        // Four rotations, and the start's own key when it went first: numbered from 1 without
        // a gap, each private.
        let files = key_files(&data);
        assert!(files.len() == 4 || files.len() == 5, "round {round}: {files:?}");
        let expected: Vec<PathBuf> =
            (1..=files.len()).map(|n| PathBuf::from(format!("key-{n:04}.pem"))).collect();
        assert_eq!(files, expected, "round {round}");
        assert!(files.iter().all(|f| mode(&data.join("keys").join(f)) == 0o600), "round {round}");
    }
}
