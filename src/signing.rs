//! Ed25519 keys and compact JWS (RFC 7515, alg `EdDSA`, RFC 8037 OKP keys).
//!
//! Keys live in `DATA_DIR/keys/key-NNNN.pem` (PKCS#8, mode 0600, created with `create_new` so two
//! processes can never overwrite each other's key). The highest number signs; every key stays in
//! the JWKS so tables signed before a rotation keep verifying. Private keys are never served.

use base64::engine::general_purpose::URL_SAFE_NO_PAD;
use base64::Engine;
use ed25519_dalek::pkcs8::spki::der::pem::LineEnding;
use ed25519_dalek::pkcs8::{DecodePrivateKey, EncodePrivateKey, EncodePublicKey};
use ed25519_dalek::{Signer, SigningKey, VerifyingKey};
use serde::Serialize;
use sha2::{Digest, Sha256};
use std::io::Write;
use std::os::unix::fs::OpenOptionsExt;
use std::path::{Path, PathBuf};
use thiserror::Error;
use utoipa::ToSchema;

#[derive(Debug, Error)]
pub enum KeyError {
    #[error("key store {path}: {source}")]
    Io { path: PathBuf, source: std::io::Error },
    #[error("key file {path} is not a PKCS#8 Ed25519 private key: {reason}")]
    Malformed { path: PathBuf, reason: String },
    #[error("random number generator failed: {0}")]
    Random(String),
}

fn io(path: &Path) -> impl FnOnce(std::io::Error) -> KeyError + '_ {
    move |source| KeyError::Io { path: path.to_path_buf(), source }
}

/// One public key as an RFC 8037 JWK.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, ToSchema)]
pub struct Jwk {
    pub kty: &'static str,
    pub crv: &'static str,
    pub x: String,
    pub kid: String,
    pub alg: &'static str,
    #[serde(rename = "use")]
    pub use_: &'static str,
}

/// The public key set served at `/.well-known/jwks.json`.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, ToSchema)]
pub struct Jwks {
    pub keys: Vec<Jwk>,
}

/// A loaded key pair with its RFC 7638 thumbprint as key id.
pub struct Key {
    pub kid: String,
    signing: SigningKey,
}

impl Key {
    fn new(signing: SigningKey) -> Self {
        Self { kid: thumbprint(&signing.verifying_key()), signing }
    }

    pub fn verifying_key(&self) -> VerifyingKey {
        self.signing.verifying_key()
    }

    pub fn jwk(&self) -> Jwk {
        Jwk {
            kty: "OKP",
            crv: "Ed25519",
            x: URL_SAFE_NO_PAD.encode(self.verifying_key().to_bytes()),
            kid: self.kid.clone(),
            alg: "EdDSA",
            use_: "sig",
        }
    }

    /// The SubjectPublicKeyInfo PEM, for verifiers that want PEM (jwt-cpp, OpenSSL).
    pub fn public_pem(&self) -> String {
        self.verifying_key().to_public_key_pem(LineEnding::LF).expect("an Ed25519 public key encodes")
    }
}

/// RFC 7638 JWK thumbprint: base64url SHA-256 of the required members in lexicographic order.
pub fn thumbprint(key: &VerifyingKey) -> String {
    let x = URL_SAFE_NO_PAD.encode(key.to_bytes());
    let canonical = format!(r#"{{"crv":"Ed25519","kty":"OKP","x":"{x}"}}"#);
    URL_SAFE_NO_PAD.encode(Sha256::digest(canonical.as_bytes()))
}

/// All keys of a data directory, oldest first; the last one signs.
pub struct Keyring {
    keys: Vec<Key>,
}

impl Keyring {
    /// Loads the keys, generating the first one when there is none.
    pub fn open(data_dir: &Path) -> Result<Self, KeyError> {
        let dir = keys_dir(data_dir)?;
        if key_files(&dir)?.is_empty() {
            add_key(&dir)?;
        }
        let keys = key_files(&dir)?.iter().map(|(_, p)| load(p)).collect::<Result<_, _>>()?;
        Ok(Self { keys })
    }

    pub fn signing_key(&self) -> &Key {
        self.keys.last().expect("a keyring holds at least one key")
    }

    pub fn get(&self, kid: &str) -> Option<&Key> {
        self.keys.iter().find(|k| k.kid == kid)
    }

    pub fn jwks(&self) -> Jwks {
        Jwks { keys: self.keys.iter().map(Key::jwk).collect() }
    }

    /// Compact JWS over exactly `payload`, with header `{"alg":"EdDSA","kid":...}`.
    pub fn sign(&self, payload: &[u8]) -> String {
        let key = self.signing_key();
        let header = serde_json::json!({"alg": "EdDSA", "kid": key.kid, "typ": "JOSE"});
        let signing_input =
            format!("{}.{}", URL_SAFE_NO_PAD.encode(header.to_string()), URL_SAFE_NO_PAD.encode(payload));
        let signature = key.signing.sign(signing_input.as_bytes());
        format!("{signing_input}.{}", URL_SAFE_NO_PAD.encode(signature.to_bytes()))
    }
}

/// Adds a key that becomes the signing key (`pdc-gains keys rotate`); returns its kid.
pub fn rotate(data_dir: &Path) -> Result<String, KeyError> {
    let dir = keys_dir(data_dir)?;
    add_key(&dir)
}

fn keys_dir(data_dir: &Path) -> Result<PathBuf, KeyError> {
    let dir = data_dir.join("keys");
    std::fs::create_dir_all(&dir).map_err(io(&dir))?;
    Ok(dir)
}

/// `key-NNNN.pem` files sorted by number.
fn key_files(dir: &Path) -> Result<Vec<(u32, PathBuf)>, KeyError> {
    let mut files = Vec::new();
    for entry in std::fs::read_dir(dir).map_err(io(dir))? {
        let path = entry.map_err(io(dir))?.path();
        let name = path.file_name().and_then(|n| n.to_str()).unwrap_or_default();
        if let Some(n) = name.strip_prefix("key-").and_then(|r| r.strip_suffix(".pem")) {
            if let Ok(n) = n.parse::<u32>() {
                files.push((n, path));
            }
        }
    }
    files.sort();
    Ok(files)
}

fn load(path: &Path) -> Result<Key, KeyError> {
    let pem = std::fs::read_to_string(path).map_err(io(path))?;
    let signing = SigningKey::from_pkcs8_pem(&pem)
        .map_err(|e| KeyError::Malformed { path: path.to_path_buf(), reason: e.to_string() })?;
    Ok(Key::new(signing))
}

/// Generates a key into the next free number, never overwriting.
fn add_key(dir: &Path) -> Result<String, KeyError> {
    let mut seed = [0u8; 32];
    getrandom::fill(&mut seed).map_err(|e| KeyError::Random(e.to_string()))?;
    let key = Key::new(SigningKey::from_bytes(&seed));
    let pem = key.signing.to_pkcs8_pem(LineEnding::LF).expect("an Ed25519 key encodes");
    let next = key_files(dir)?.last().map_or(1, |(n, _)| n + 1);
    let path = dir.join(format!("key-{next:04}.pem"));
    write_private(&path, pem.as_bytes())?;
    Ok(key.kid)
}

/// Creates `path` with mode 0600 from the start (no window where it is world-readable), fails
/// if it exists, and makes it appear whole or not at all: the contents go to `NAME.partial`,
/// synced, then are hard-linked to `path` (atomic, and unlike rename never replaces an existing
/// file) and the directory is synced. A `kill -9` mid-write leaves only a `.partial` file, which
/// the next attempt discards, instead of an empty key or token that would stop every start.
pub fn write_private(path: &Path, contents: &[u8]) -> Result<(), KeyError> {
    let mut partial = path.as_os_str().to_owned();
    partial.push(".partial");
    let partial = PathBuf::from(partial);
    match std::fs::remove_file(&partial) {
        Err(e) if e.kind() != std::io::ErrorKind::NotFound => return Err(io(&partial)(e)),
        _ => {}
    }
    let mut file = std::fs::OpenOptions::new()
        .write(true)
        .create_new(true)
        .mode(0o600)
        .open(&partial)
        .map_err(io(&partial))?;
    file.write_all(contents).and_then(|_| file.sync_all()).map_err(io(&partial))?;
    drop(file);
    let linked = std::fs::hard_link(&partial, path).map_err(io(path));
    let _ = std::fs::remove_file(&partial);
    linked?;
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::File::open(dir).and_then(|d| d.sync_all()).map_err(io(dir))?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use ed25519_dalek::{Signature, Verifier};
    use std::os::unix::fs::PermissionsExt;

    fn verify(keyring: &Keyring, jws: &str) -> bool {
        let (input, sig) = jws.rsplit_once('.').unwrap();
        let header: serde_json::Value =
            serde_json::from_slice(&URL_SAFE_NO_PAD.decode(input.split('.').next().unwrap()).unwrap())
                .unwrap();
        let key = keyring.get(header["kid"].as_str().unwrap()).unwrap();
        let sig = Signature::from_slice(&URL_SAFE_NO_PAD.decode(sig).unwrap()).unwrap();
        key.verifying_key().verify(input.as_bytes(), &sig).is_ok()
    }

    #[test]
    fn private_files_appear_whole_and_are_never_replaced() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("secret");
        // What a write killed half-way leaves behind is discarded, not trusted.
        std::fs::write(dir.path().join("secret.partial"), b"").unwrap();
        write_private(&path, b"first").unwrap();
        assert_eq!(std::fs::read(&path).unwrap(), b"first");
        assert_eq!(std::fs::metadata(&path).unwrap().permissions().mode() & 0o777, 0o600);
        assert!(!dir.path().join("secret.partial").exists());
        assert!(write_private(&path, b"second").is_err(), "an existing file is never replaced");
        assert_eq!(std::fs::read(&path).unwrap(), b"first");
    }

    #[test]
    fn keys_are_private_persistent_and_rotate() {
        let dir = tempfile::tempdir().unwrap();
        let first = Keyring::open(dir.path()).unwrap();
        let path = dir.path().join("keys/key-0001.pem");
        assert_eq!(std::fs::metadata(&path).unwrap().permissions().mode() & 0o777, 0o600);
        let jws = first.sign(b"{\"a\":1}");
        assert_eq!(Keyring::open(dir.path()).unwrap().signing_key().kid, first.signing_key().kid);
        let kid = rotate(dir.path()).unwrap();
        let second = Keyring::open(dir.path()).unwrap();
        assert_eq!(second.signing_key().kid, kid);
        assert_eq!(second.jwks().keys.len(), 2);
        assert!(verify(&second, &jws), "old signatures verify after rotation");
        let mut tampered = jws.clone().into_bytes();
        let i = tampered.len() - 3;
        tampered[i] = if tampered[i] == b'A' { b'B' } else { b'A' };
        assert!(!verify(&second, std::str::from_utf8(&tampered).unwrap()));
    }

    #[test]
    fn pem_is_spki() {
        let dir = tempfile::tempdir().unwrap();
        let pem = Keyring::open(dir.path()).unwrap().signing_key().public_pem();
        assert!(pem.starts_with("-----BEGIN PUBLIC KEY-----"));
    }
}
