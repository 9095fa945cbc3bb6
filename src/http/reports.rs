//! `report.svg` as served: derived, not stored. A table's report is drawn from the table alone
//! ([`pdc_core::report_of`]: the loops its figure draws run again, deterministic, the same bytes
//! as the figure drawn when the table was made), on demand, on one solver thread (as a
//! synthesis: `--synthesis-workers` counts cores), and each coding of it is kept in a bounded
//! cache, so that a client fetching a report costs the service a copy, not a render. The
//! database keeps the table only (a paper-case table was 115.6 KiB with its report, issue 26).
//!
//! The validator is known before any work: it follows from the table id, the core's
//! [`pdc_core::SOURCE_ID`] (a core that could draw another figure gives another tag) and the
//! coding, so a revalidation is answered 304 without reading or drawing anything.
//!
//! The work for a report not in the cache is bounded like any other work:
//! - [`RENDERS`] report jobs at once (running or waiting); a report that finds no place is
//!   refused at once with 503 and `Retry-After` rather than piling up;
//! - each is admitted into the service's solver pool (`--synthesis-workers`,
//!   `--synthesis-queue`, `--solver-priority`) like a synthesis, and refused with 503 when the
//!   pool is full;
//! - identical requests meanwhile wait for that one result (a flood of one report costs one
//!   render), and take no place in the queue.
//!
//! Tables stored with a report by an older version keep it in the database; it is served when
//! the report can no longer be derived (a table without a guarantee, or a specification an
//! older core accepted).

use super::error::ApiError;
use super::solver_threads::{run_blocking, SOLVER_THREADS};
use super::ApiContext;
use crate::store::Svg;
use axum::http::{header, HeaderMap};
use bytes::Bytes;
use pdc_core::{Effort, GainTable};
use std::sync::Arc;
use tokio::sync::Semaphore;

/// Bytes of encoded reports kept (64 MiB): a paper-case report is about 60 KB in zstd, 86 KB
/// gzipped and 436 KB plain, so that holds some 600 tables' gzipped reports, or 110 in all three
/// codings. An encoding evicted is drawn again on demand.
pub(super) const CACHE_BYTES: u64 = 64 * 1024 * 1024;

/// Report jobs admitted at once, running or waiting for the solver pool (each takes ~0.1 s of
/// CPU): they never take more than that many of the pool's places.
const RENDERS: usize = 4;

/// The zstd level a report is served at: fast (~3 ms for a paper-case report), since the
/// encoding is made on demand and kept only in memory.
const SERVED_ZSTD_LEVEL: i32 = 3;

/// What a refused client is told to wait: the queue drains in a fraction of that.
const RETRY_AFTER_SECS: u64 = 1;

/// The content codings a report is served in.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub(crate) enum Coding {
    Zstd,
    Gzip,
    Identity,
}

impl Coding {
    /// zstd when accepted, else gzip when accepted, else none: the choice depends on the
    /// request alone (not on how a report happens to be stored), so that the entity tag is
    /// known before any work.
    pub(crate) fn negotiate(headers: &HeaderMap) -> Self {
        if accepts(headers, "zstd") {
            Self::Zstd
        } else if accepts(headers, "gzip") {
            Self::Gzip
        } else {
            Self::Identity
        }
    }

    /// The `Content-Encoding` value (`None` for the plain SVG).
    pub(crate) fn content_encoding(self) -> Option<&'static str> {
        match self {
            Self::Zstd => Some("zstd"),
            Self::Gzip => Some("gzip"),
            Self::Identity => None,
        }
    }

    /// The report in this coding (the recoding, if any, done here: call it on a solver thread).
    fn encode(self, svg: &Svg) -> std::io::Result<Vec<u8>> {
        match (self, svg) {
            (Self::Zstd, Svg::Plain(plain)) => zstd::bulk::compress(plain, SERVED_ZSTD_LEVEL),
            _ => self.encode_stored(svg),
        }
    }

    fn encode_stored(self, svg: &Svg) -> std::io::Result<Vec<u8>> {
        match self {
            Self::Zstd => svg.zstd(),
            Self::Gzip => svg.gzip(),
            Self::Identity => svg.plain(),
        }
    }
}

/// One strong validator per representation (RFC 9110, section 8.8.3), from the table id, the
/// core that draws the report and the coding alone: a table's report never changes while the
/// core does not.
pub(super) fn etag(id: &str, coding: Coding) -> String {
    etag_of(id, pdc_core::SOURCE_ID, coding)
}

fn etag_of(id: &str, core: &str, coding: Coding) -> String {
    format!("\"{id}.{core}{}\"", coding.content_encoding().map(|e| format!("-{e}")).unwrap_or_default())
}

/// Whether `Accept-Encoding` lists `coding` (or `*`) with a non-zero quality (RFC 9110, 12.5.3).
fn accepts(headers: &HeaderMap, coding: &str) -> bool {
    // The coding's own weight (the highest when named twice) wins over `*`'s (RFC 9110 12.5.3):
    // `zstd;q=0, *` refuses zstd.
    let (mut named, mut any) = (None::<f32>, None::<f32>);
    let items = headers.get_all(header::ACCEPT_ENCODING).iter().filter_map(|v| v.to_str().ok());
    for item in items.flat_map(|v| v.split(',')) {
        let mut parts = item.split(';');
        let name = parts.next().unwrap_or("").trim();
        let q = parts
            .filter_map(|p| p.trim().strip_prefix("q=").or_else(|| p.trim().strip_prefix("Q=")))
            .find_map(|q| q.trim().parse::<f32>().ok())
            .unwrap_or(1.0);
        let alias = coding == "gzip" && name.eq_ignore_ascii_case("x-gzip");
        if name.eq_ignore_ascii_case(coding) || alias {
            named = Some(named.map_or(q, |n| n.max(q)));
        } else if name == "*" {
            any = Some(any.map_or(q, |a| a.max(q)));
        }
    }
    named.or(any).is_some_and(|q| q > 0.0)
}

/// Weighs a cached encoding by its bytes (plus its key and bookkeeping, roughly).
#[derive(Clone)]
struct ByBytes;

impl quick_cache::Weighter<(String, Coding), Bytes> for ByBytes {
    fn weight(&self, _key: &(String, Coding), value: &Bytes) -> u64 {
        value.len() as u64 + 128
    }
}

/// The encoded reports and the admission of their rendering.
pub(crate) struct Reports {
    encoded: quick_cache::sync::Cache<(String, Coding), Bytes, ByBytes>,
    /// Report jobs at once; none left means 503.
    admission: Arc<Semaphore>,
}

impl Default for Reports {
    fn default() -> Self {
        Self {
            encoded: quick_cache::sync::Cache::with_weighter(1024, CACHE_BYTES, ByBytes),
            admission: Arc::new(Semaphore::new(RENDERS)),
        }
    }
}

/// What is known of a report without drawing it (for HEAD).
pub(crate) enum Known {
    /// In the cache: its length.
    Cached(usize),
    /// The table exists; its report is not drawn in this coding yet.
    NotDrawn,
}

impl Reports {
    /// The report of table `id` in `coding`: from the cache, else drawn (or recoded from the
    /// plain form when that is cached) on a solver thread, and cached. 404 when there is no such
    /// table or no report can be drawn for it; 503 when the report jobs or the solver pool are
    /// full.
    pub(crate) async fn get(&self, ctx: &ApiContext, id: &str, coding: Coding) -> Result<Bytes, ApiError> {
        let key = (id.to_string(), coding);
        let guard = match self.encoded.get_value_or_guard_async(&key).await {
            Ok(bytes) => return Ok(bytes),
            Err(guard) => guard,
        };
        let bytes = self.encode(ctx, id, coding).await?;
        // Not cached when over the capacity, or evicted at once: served all the same.
        let _ = guard.insert(bytes.clone());
        Ok(bytes)
    }

    /// For HEAD: whether the report's table exists (404 if not), without drawing anything.
    pub(crate) async fn known(&self, ctx: &ApiContext, id: &str, coding: Coding) -> Result<Known, ApiError> {
        if let Some(bytes) = self.encoded.get(&(id.to_string(), coding)) {
            return Ok(Known::Cached(bytes.len()));
        }
        ctx.table(id).await?.ok_or_else(|| ApiError::NotFound(format!("no gain table {id}")))?;
        Ok(Known::NotDrawn)
    }

    /// A place among the report jobs, or 503 at once.
    fn admit(&self) -> Result<tokio::sync::OwnedSemaphorePermit, ApiError> {
        Arc::clone(&self.admission)
            .try_acquire_owned()
            .map_err(|_| ApiError::ReportsBusy { retry_after_secs: RETRY_AFTER_SECS })
    }

    /// Draws the report (or takes its plain form from the cache) and encodes it, on a solver
    /// thread of the service's pool; the plain form is cached on the way, so that another
    /// coding costs an encoding, not a render.
    async fn encode(&self, ctx: &ApiContext, id: &str, coding: Coding) -> Result<Bytes, ApiError> {
        let _admitted = self.admit()?;
        let plain_key = (id.to_string(), Coding::Identity);
        if let Some(plain) = self.encoded.get(&plain_key) {
            let svg = Svg::Plain(plain.to_vec());
            return recode(ctx, id, coding, svg).await;
        }
        let cached = ctx.table(id).await?.ok_or_else(|| ApiError::NotFound(format!("no gain table {id}")))?;
        let document = cached.document.clone();
        let drawn = run_blocking(ctx, move || -> Result<Option<(Bytes, Vec<u8>)>, String> {
            let table = table_of(&document)?;
            let Some(svg) =
                pdc_core::report_of(&table, Effort { threads: SOLVER_THREADS }).map_err(|e| e.to_string())?
            else {
                return Ok(None);
            };
            let plain = Bytes::from(svg.into_bytes());
            let encoded = coding.encode(&Svg::Plain(plain.to_vec())).map_err(|e| e.to_string())?;
            Ok(Some((plain, encoded)))
        })
        .await?;
        match drawn {
            Ok(Some((plain, encoded))) => {
                ctx.metrics().report_drawn();
                self.encoded.insert(plain_key, plain);
                Ok(Bytes::from(encoded))
            }
            Ok(None) => Err(ApiError::NotFound(format!(
                "no report for gain table {id}: it cannot be drawn within {} bytes",
                pdc_core::plot::MAX_REPORT_BYTES
            ))),
            Err(reason) => {
                // An older version's table: its stored report, when it has one.
                let svg = stored(ctx, id).await.map_err(|_| {
                    ApiError::NotFound(format!(
                        "no report for gain table {id}: it cannot be derived ({reason})"
                    ))
                })?;
                recode(ctx, id, coding, svg).await
            }
        }
    }
}

/// The table in a served document (`{"id", "table", "jws"}`).
fn table_of(document: &[u8]) -> Result<GainTable, String> {
    #[derive(serde::Deserialize)]
    struct Document {
        table: GainTable,
    }
    serde_json::from_slice::<Document>(document)
        .map(|d| d.table)
        .map_err(|e| format!("the stored table does not parse: {e}"))
}

/// A report in `coding`, recoded on a solver thread.
async fn recode(ctx: &ApiContext, id: &str, coding: Coding, svg: Svg) -> Result<Bytes, ApiError> {
    run_blocking(ctx, move || coding.encode(&svg))
        .await?
        .map(Bytes::from)
        .map_err(|e| ApiError::Internal(format!("the report of {id} cannot be encoded: {e}")))
}

/// The stored report of table `id` (an older version's); 404 when there is no such table or
/// it has none.
async fn stored(ctx: &ApiContext, id: &str) -> Result<Svg, ApiError> {
    let key = id.to_string();
    ctx.with_store(move |s| s.report(&key))
        .await?
        .ok_or_else(|| ApiError::NotFound(format!("no gain table {id}")))?
        .ok_or_else(|| ApiError::NotFound(format!("no report for gain table {id}")))
}

#[cfg(test)]
mod tests {
    use super::*;
    use axum::http::HeaderValue;

    fn with(value: &'static str) -> HeaderMap {
        let mut h = HeaderMap::new();
        h.insert(header::ACCEPT_ENCODING, HeaderValue::from_static(value));
        h
    }

    #[test]
    fn a_coding_is_used_only_when_accepted() {
        let gzip = |v: &'static str| accepts(&with(v), "gzip");
        assert!(gzip("gzip, deflate, br"));
        assert!(gzip("br;q=1.0, GZIP;q=0.5"));
        assert!(gzip("*"));
        assert!(!gzip("gzip;q=0, br"));
        assert!(!gzip("identity"));
        assert!(!accepts(&HeaderMap::new(), "gzip"));
        assert!(accepts(&with("gzip, zstd"), "zstd"));
        assert!(!accepts(&with("gzip"), "zstd"));
        assert!(!accepts(&with("zstd;q=0, *"), "zstd"), "a coding refused by name stays refused");
        assert!(accepts(&with("zstd;q=0, *"), "gzip"));
        assert!(!accepts(&with("*;q=0"), "gzip"));
    }

    #[test]
    fn the_coding_and_its_tag_follow_the_request_alone() {
        assert_eq!(Coding::negotiate(&with("gzip, zstd")), Coding::Zstd);
        assert_eq!(Coding::negotiate(&with("gzip, deflate")), Coding::Gzip);
        assert_eq!(Coding::negotiate(&HeaderMap::new()), Coding::Identity);
        assert_eq!(etag_of("ab", "c0", Coding::Gzip), "\"ab.c0-gzip\"");
        assert_eq!(etag_of("ab", "c0", Coding::Identity), "\"ab.c0\"");
        assert_eq!(etag("ab", Coding::Zstd), format!("\"ab.{}-zstd\"", pdc_core::SOURCE_ID));
    }

    #[test]
    fn every_coding_of_a_stored_report_is_the_same_svg() {
        let svg = "<svg>".to_string() + &"<path d=\"M0 0L1 1\"/>".repeat(500) + "</svg>";
        for stored in [Svg::compress_at(&svg, 3), Svg::Plain(svg.clone().into_bytes())] {
            let zstd = Coding::Zstd.encode(&stored).unwrap();
            assert_eq!(zstd::stream::decode_all(&zstd[..]).unwrap(), svg.as_bytes());
            let gzip = Coding::Gzip.encode(&stored).unwrap();
            let mut plain = Vec::new();
            std::io::Read::read_to_end(&mut flate2::read::GzDecoder::new(&gzip[..]), &mut plain).unwrap();
            assert_eq!(plain, svg.as_bytes());
            assert_eq!(Coding::Identity.encode(&stored).unwrap(), svg.as_bytes());
        }
    }
}
