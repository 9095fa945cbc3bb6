//! `/v1/gain-tables`: synthesize, certify, sign and store; fetch; list; report.

use super::auth::Writer;
use super::context::servable;
use super::error::ApiError;
use super::extract::{wants_jose, Body, ParseBody, Path, Query};
use super::problems;
use super::reports::{self, Coding, Known};
use super::single_flight::{Lead, Role};
use super::solver_threads::{admit, Admission, SOLVER_THREADS};
use super::ApiContext;
use crate::store::{StoredTable, Written};
use axum::extract::State;
use axum::http::{header, HeaderMap, HeaderValue, Method, StatusCode};
use axum::response::{IntoResponse, Response};
use bytes::Bytes;
use pdc_core::InputError;
use pdc_core::UnplannedSpecification;
use pdc_core::{is_table_id, table_id, GainTable, Provenance, SolverInfo};
use pdc_core::{Effort, Infeasibility, Refusal};
use serde::{Deserialize, Serialize};
use serde_json::value::RawValue;
use std::sync::Arc;
use utoipa::{IntoParams, ToSchema};
use utoipa_axum::router::OpenApiRouter;
use utoipa_axum::routes;

pub(super) fn router() -> OpenApiRouter<ApiContext> {
    OpenApiRouter::new()
        .routes(routes!(create_table, list_tables))
        .routes(routes!(get_table))
        .routes(routes!(get_report))
}

/// Parsing alone: planning the trajectory is admitted work (see [`create_table`]).
impl ParseBody for UnplannedSpecification {
    fn parse(text: &str) -> Result<Self, InputError> {
        UnplannedSpecification::from_json(text)
    }
}

/// `GET /v1/gain-tables/{id}`: the table (byte for byte the JWS payload) and its JWS.
#[derive(Serialize, ToSchema)]
pub(super) struct GainTableDocument<'a> {
    pub(crate) id: &'a str,
    #[schema(value_type = GainTable)]
    pub(crate) table: &'a RawValue,
    /// Compact JWS (EdDSA) whose payload is exactly `table`.
    pub(crate) jws: &'a str,
}

/// A table ready to serve: the document body and the compact JWS.
pub(crate) struct CachedTable {
    pub(super) document: Bytes,
    pub(super) jws: Bytes,
}

impl CachedTable {
    pub(super) fn from_stored(t: &StoredTable) -> Result<Self, ApiError> {
        let table = RawValue::from_string(t.table_json.clone())
            .map_err(|e| ApiError::Internal(format!("stored table {} is not JSON: {e}", t.id)))?;
        let document = serde_json::to_vec(&GainTableDocument { id: &t.id, table: &table, jws: &t.jws })
            .expect("a document serializes");
        Ok(Self { document: document.into(), jws: t.jws.clone().into_bytes().into() })
    }

    /// JSON document, or the bare JWS under `Accept: application/jose`; `Vary: Accept` says so
    /// to caches (one URL, two representations).
    pub(crate) fn respond(&self, status: StatusCode, headers: &HeaderMap) -> Response {
        let (content_type, body) = if wants_jose(headers) {
            ("application/jose", self.jws.clone())
        } else {
            ("application/json", self.document.clone())
        };
        let headers = [
            (header::CONTENT_TYPE, HeaderValue::from_static(content_type)),
            (header::VARY, HeaderValue::from_static("Accept")),
        ];
        (status, headers, body).into_response()
    }
}

/// [`ApiContext::table`], with 404 for an unknown id.
pub(super) async fn load(ctx: &ApiContext, id: &str) -> Result<Arc<CachedTable>, ApiError> {
    ctx.table(id).await?.ok_or_else(|| ApiError::NotFound(format!("no gain table {id}")))
}

/// Signs and stores a certified table; an identical concurrent request may have won the race.
/// No report is stored with it: `report.svg` is derived from the table (see [`super::reports`]).
async fn store_table(
    ctx: &ApiContext,
    writer: &Writer,
    table: GainTable,
    hash: String,
) -> Result<(Written, StoredTable), ApiError> {
    let table_json = serde_json::to_string(&table).expect("a table serializes");
    let stored = StoredTable {
        id: table.id.clone(),
        jws: ctx.keys().sign(table_json.as_bytes()),
        table_json,
        key_id: table.provenance.key_id.clone(),
        created_at: table.provenance.created_at.clone(),
    };
    let writer = writer.clone();
    let (written, stored) = ctx
        .with_store(move |s| {
            let written = s.insert_table(&stored, &hash, None, writer.name())?;
            match written {
                Written::Created => Ok((written, Some(stored))),
                Written::Existed => Ok((written, s.table(&stored.id)?)),
            }
        })
        .await?;
    let stored = stored.ok_or_else(|| ApiError::Internal("a stored table vanished".into()))?;
    Ok((written, stored))
}

/// 201 for the request that created the table, 200 for any other (it existed, or another
/// identical request in flight made it).
fn created(made: &MadeTable, headers: &HeaderMap, leader: bool) -> Response {
    let status =
        if leader && made.written == Written::Created { StatusCode::CREATED } else { StatusCode::OK };
    let mut response = made.table.respond(status, headers);
    let location = HeaderValue::from_str(&format!("/v1/gain-tables/{}", made.id)).expect("ids are ASCII");
    response.headers_mut().insert(header::LOCATION, location);
    response
}

/// Synthesize, certify, sign and store a gain table (content-addressed: the same specification
/// answers 200 with the same table; identical requests in flight share one synthesis).
#[utoipa::path(
    post, path = "/v1/gain-tables", tag = "gain-tables",
    request_body = pdc_core::TableSpecificationDoc,
    security(("bearer" = [])),
    responses(
        (status = 201, description = "Created", body = GainTableDocument, headers(("Location" = String)),
            links(
                ("GetTable" = (operation_id = "get_table", parameters(("id" = "$response.body#/id")))),
                ("GetReport" = (operation_id = "get_report", parameters(("id" = "$response.body#/id")))),
            )),
        (status = 200, description = "The table of this specification already exists", body = GainTableDocument,
            headers(("Location" = String))),
        problems::CreateTable,
    )
)]
pub(super) async fn create_table(
    State(ctx): State<ApiContext>,
    writer: Writer,
    headers: HeaderMap,
    Body(request): Body<UnplannedSpecification>,
) -> Result<Response, ApiError> {
    // Every check that needs no planning runs here (microseconds), so that bad input is 422
    // even when the synthesis queue is full; planning and everything after it is admitted work.
    request.check().map_err(ApiError::InvalidInput)?;
    let key = request.hash();
    let hash = match request.with_given_bounds() {
        Some(r) => Some(r.map_err(ApiError::InvalidInput)?.hash()),
        None => ctx.planned(&key),
    };
    if let Some(hash) = hash {
        if let Some(made) = known(&ctx, &hash).await? {
            return Ok(created(&made, &headers, false));
        }
    }
    // A table that could not be stored is not worth a synthesis: 503 (or 507) now, not after it.
    ctx.with_store(|s| s.check_writable()).await?;
    let (outcome, leader) = match ctx.tables_in_flight().follow(&key) {
        Some(outcome) => (outcome, false),
        None => {
            let admission = admit(&ctx)?;
            match ctx.tables_in_flight().lead(&key) {
                Role::Follower(outcome) => (outcome, false),
                Role::Leader(lead) => {
                    let outcome = lead.outcome();
                    // Detached: a client that disconnects does not cancel its synthesis; the
                    // table is stored (or the refusal remembered) for the next identical request.
                    tokio::spawn(lead_table(ctx.clone(), writer, request, key, admission, lead));
                    (outcome, true)
                }
            }
        }
    };
    let made = outcome.wait().await.map_err(|e| ApiError::Internal(e.to_string()))??;
    Ok(created(&made, &headers, leader))
}

/// A table made (or found) for a request.
#[derive(Clone)]
pub(crate) struct MadeTable {
    id: String,
    table: Arc<CachedTable>,
    written: Written,
}

/// The answer already known for a specification hash: its stored table, or its infeasibility.
async fn known(ctx: &ApiContext, hash: &str) -> Result<Option<MadeTable>, ApiError> {
    let id = table_id(hash);
    if let Some(table) = ctx.table(&id).await? {
        return Ok(Some(MadeTable { id, table, written: Written::Existed }));
    }
    match ctx.infeasibility(hash).await? {
        Some(answer) => Err(ApiError::Infeasible(Box::new((*answer).clone()))),
        None => Ok(None),
    }
}

/// The answer of a refused synthesis. Only an infeasibility is ever remembered (and only a proven
/// one, see [`ApiContext::remember_infeasibility`]): an undecided answer claims nothing, and another attempt
/// may decide it, so it is neither kept in memory nor stored, and no later request is served it.
fn refused(refusal: Refusal) -> ApiError {
    match refusal {
        Refusal::Infeasible(i) => ApiError::Infeasible(i),
        Refusal::Undecided(u) => ApiError::Undecided(u),
        Refusal::Invalid(e) => ApiError::InvalidInput(e),
        Refusal::VerificationFailed(f) => ApiError::VerificationFailed {
            kind: f.kind.name(),
            case: f.case.name(),
            scenario: f.scenario,
            reason: f.reason,
            report: Box::new(f.verification),
        },
    }
}

/// The infeasibility an answer is remembered by: a proven one, nothing else (an undecided
/// answer above all).
fn to_remember(answer: &ApiError) -> Option<&Infeasibility> {
    match answer {
        ApiError::Infeasible(i) if servable(i) => Some(i),
        _ => None,
    }
}

/// Leads one table's job to its end and publishes the outcome to every request waiting for it.
async fn lead_table(
    ctx: ApiContext,
    writer: Writer,
    request: UnplannedSpecification,
    key: String,
    admission: Admission,
    lead: Lead<Result<MadeTable, ApiError>>,
) {
    let outcome = plan_synthesize_and_store(&ctx, &writer, request, &key, &admission).await;
    drop(admission);
    lead.finish(outcome);
}

/// The admitted part of `POST /v1/gain-tables`: planning (when the trajectory supplies the
/// velocity bounds), synthesis and verification on solver threads, then signing and storing.
async fn plan_synthesize_and_store(
    ctx: &ApiContext,
    writer: &Writer,
    request: UnplannedSpecification,
    key: &str,
    admission: &Admission,
) -> Result<MadeTable, ApiError> {
    let (request, planned) = if request.needs_planning() {
        let (request, planned) =
            admission.run(move || request.plan()).await?.map_err(ApiError::InvalidInput)?;
        let hash = request.hash();
        ctx.remember_planned(key, &hash);
        if let Some(made) = known(ctx, &hash).await? {
            return Ok(made);
        }
        (request, planned)
    } else {
        (request.plan().map_err(ApiError::InvalidInput)?.0, None)
    };
    let hash = request.hash();
    // Validation too runs on the solver thread: it plans the verification trajectory (the
    // paper's when none is given: ~6 ms) unless `planned` holds it already.
    let effort = Effort { threads: SOLVER_THREADS };
    // The report is not drawn here: it is derived from the stored table on demand.
    let made = move || pdc_core::make_table(request, planned, effort);
    let verified = match admission.run(made).await? {
        Ok(verified) => verified,
        Err(refusal) => {
            let answer = refused(refusal);
            if let Some(i) = to_remember(&answer) {
                ctx.remember_infeasibility(&hash, i).await;
            }
            // An undecided answer reaches the requests in flight for it (one outcome answers
            // them all, see `single_flight`), and no other: the key is freed with it.
            return Err(answer);
        }
    };
    let provenance = Provenance {
        service_version: env!("CARGO_PKG_VERSION").into(),
        solver: SolverInfo::clarabel(),
        specification_hash: hash.clone(),
        created_at: crate::timestamps::now_rfc3339(),
        key_id: ctx.keys().signing_key().kid.clone(),
    };
    let table = verified.into_table(provenance);
    let id = table.id.clone();
    let (written, stored) = store_table(ctx, writer, table, hash).await?;
    let cached = ctx.keep_table(&stored)?;
    tracing::info!(%id, created = written == Written::Created, by = writer.name(), "gain table stored");
    Ok(MadeTable { id, table: cached, written })
}

/// Export formats of `GET /v1/gain-tables/{id}`.
#[derive(ToSchema)]
#[schema(rename_all = "kebab-case")]
#[allow(dead_code)]
pub(super) enum ExportFormat {
    Json,
    Ros2,
    CHeader,
}

#[derive(Deserialize, IntoParams)]
#[into_params(parameter_in = Query)]
pub(super) struct ExportParams {
    /// `json` (default: the document, or the JWS under `Accept: application/jose`), `ros2` (a
    /// ROS 2 parameter file) or `c-header` (a C header of `static const double` arrays).
    #[param(value_type = Option<ExportFormat>, inline)]
    pub(crate) format: Option<String>,
    /// ROS 2 node name for `format=ros2` (default `pdc_controller`).
    #[param(pattern = "^[A-Za-z_][A-Za-z0-9_]{0,254}$", max_length = 255)]
    pub(crate) node: Option<String>,
}

/// The table of a cached document, parsed for an export.
fn parsed_table(cached: &CachedTable) -> Result<GainTable, ApiError> {
    #[derive(Deserialize)]
    struct Doc {
        table: GainTable,
    }
    serde_json::from_slice::<Doc>(&cached.document)
        .map(|d| d.table)
        .map_err(|e| ApiError::Internal(format!("a stored table does not parse: {e}")))
}

/// The response for `format` (validated first, so a bad parameter is 400 even for unknown ids).
pub(super) async fn respond_in_format(
    ctx: &ApiContext,
    id: &str,
    params: ExportParams,
    headers: &HeaderMap,
) -> Result<Response, ApiError> {
    use pdc_core::export::{c_header, ros2_params, validate_node_name, Format, DEFAULT_NODE};
    let format = params
        .format
        .as_deref()
        .map(Format::parse)
        .transpose()
        .map_err(|e| ApiError::InvalidParameter(InputError::new("format", e)))?
        .unwrap_or(Format::Json);
    let node = params.node.unwrap_or_else(|| DEFAULT_NODE.to_string());
    validate_node_name(&node).map_err(|e| ApiError::InvalidParameter(InputError::new("node", e)))?;
    let cached = load(ctx, id).await?;
    let (content_type, body, extension) = match format {
        Format::Json => return Ok(cached.respond(StatusCode::OK, headers)),
        Format::Ros2 => ("application/yaml", ros2_params(&parsed_table(&cached)?, &node), "yaml"),
        Format::CHeader => ("text/x-c; charset=utf-8", c_header(&parsed_table(&cached)?), "h"),
    };
    let table_id = cached_id(&cached, id);
    let disposition =
        HeaderValue::from_str(&format!("inline; filename=\"pdc_gains_{table_id}.{extension}\""))
            .expect("ids are ASCII");
    Ok((
        [
            (header::CONTENT_TYPE, HeaderValue::from_static(content_type)),
            (header::CONTENT_DISPOSITION, disposition),
        ],
        body,
    )
        .into_response())
}

/// The table id of a cached document (a profile name resolves to it).
fn cached_id(cached: &CachedTable, fallback: &str) -> String {
    #[derive(Deserialize)]
    struct Doc {
        id: String,
    }
    serde_json::from_slice::<Doc>(&cached.document).map(|d| d.id).unwrap_or_else(|_| fallback.to_string())
}

/// A signed gain table; `Accept: application/jose` gives the compact JWS alone, `format=ros2` a
/// ROS 2 parameter file, `format=c-header` a C header.
#[utoipa::path(
    get, path = "/v1/gain-tables/{id}", tag = "gain-tables",
    params(("id" = String, Path, description = "Table id (32 hex digits)"), ExportParams),
    responses(
        (status = 200, description = "The table and its JWS (or the JWS alone under Accept: application/jose; a ROS 2 parameter file for format=ros2; a C header for format=c-header)",
            content((GainTableDocument = "application/json"), (String = "application/jose"),
                (String = "application/yaml"), (String = "text/x-c"))),
        problems::GetTable,
    )
)]
pub(super) async fn get_table(
    State(ctx): State<ApiContext>,
    Path(id): Path<String>,
    Query(params): Query<ExportParams>,
    headers: HeaderMap,
) -> Result<Response, ApiError> {
    respond_in_format(&ctx, &id, params, &headers).await
}

#[derive(Deserialize, IntoParams)]
#[into_params(parameter_in = Query)]
pub(super) struct ListParams {
    /// Page size, 1 to 100 (default 20).
    #[param(minimum = 1, maximum = 100)]
    pub(crate) limit: Option<u32>,
    /// Return ids after this one (the previous page's `next`).
    pub(crate) after: Option<String>,
}

#[derive(Serialize, ToSchema)]
pub(super) struct TableSummary {
    pub(crate) id: String,
    pub(crate) specification_hash: String,
    pub(crate) key_id: String,
    pub(crate) created_at: String,
}

#[derive(Serialize, ToSchema)]
pub(super) struct TablePage {
    pub(crate) items: Vec<TableSummary>,
    /// Pass as `after` for the next page; `null` on the last page.
    pub(crate) next: Option<String>,
}

const MAX_PAGE: u32 = 100;

/// Table summaries in id order, keyset-paged.
#[utoipa::path(
    get, path = "/v1/gain-tables", tag = "gain-tables",
    params(ListParams),
    responses(
        (status = 200, description = "A page of summaries", body = TablePage),
        problems::ListTables,
    )
)]
pub(super) async fn list_tables(
    State(ctx): State<ApiContext>,
    Query(params): Query<ListParams>,
) -> Result<axum::Json<TablePage>, ApiError> {
    let limit = params.limit.unwrap_or(20);
    if !(1..=MAX_PAGE).contains(&limit) {
        return Err(ApiError::InvalidParameter(InputError::new("limit", format!("must be 1 to {MAX_PAGE}"))));
    }
    let after = params.after;
    let rows = ctx.with_store(move |s| s.list(after.as_deref(), limit)).await?;
    let next = (rows.len() == limit as usize).then(|| rows.last().map(|r| r.id.clone())).flatten();
    let items = rows
        .into_iter()
        .map(|r| TableSummary {
            id: r.id,
            specification_hash: r.specification_hash,
            key_id: r.key_id,
            created_at: r.created_at,
        })
        .collect();
    Ok(axum::Json(TablePage { items, next }))
}

/// The table's SVG report, once one has been rendered for it. Sent zstd-compressed to clients
/// that accept zstd, gzip-compressed to those that accept gzip, plain to the others; each
/// encoding is made once and cached (see [`super::reports`]). A table's report never changes,
/// so it may be cached for good, and a revalidation or a HEAD is answered without encoding.
#[utoipa::path(
    get, path = "/v1/gain-tables/{id}/report.svg", tag = "gain-tables",
    params(("id" = String, Path, description = "Table id")),
    responses(
        (status = 200, description = "SVG report (`Content-Encoding: zstd` or `gzip` when accepted)", content_type = "image/svg+xml", body = String,
            headers(("ETag" = String), ("Cache-Control" = String), ("Vary" = String))),
        (status = 304, description = "Not modified (If-None-Match)"),
        problems::GetReport,
    )
)]
pub(super) async fn get_report(
    State(ctx): State<ApiContext>,
    method: Method,
    Path(id): Path<String>,
    headers: HeaderMap,
) -> Result<Response, ApiError> {
    if !is_table_id(&id) {
        return Err(ApiError::NotFound(format!("no gain table {id}")));
    }
    let coding = Coding::negotiate(&headers);
    let etag = reports::etag(&id, coding);
    // Before any work: the tag follows from the id and the coding.
    let revalidation = if_none_match(&headers, &etag);
    if revalidation == Some(Precondition::Tag) {
        return Ok(report_headers(StatusCode::NOT_MODIFIED.into_response(), &etag, None));
    }
    let response = if method == Method::HEAD {
        match ctx.reports().known(&ctx, &id, coding).await? {
            Known::Cached(length) => {
                let mut response = StatusCode::OK.into_response();
                response.headers_mut().insert(header::CONTENT_LENGTH, HeaderValue::from(length));
                response
            }
            // Its length is not known without encoding it: none is sent (RFC 9110, 8.6).
            Known::NotDrawn => axum::body::Body::new(UnknownLength).into_response(),
        }
    } else {
        ctx.reports().get(&ctx, &id, coding).await?.into_response()
    };
    if revalidation == Some(Precondition::Any) {
        return Ok(report_headers(StatusCode::NOT_MODIFIED.into_response(), &etag, None));
    }
    Ok(report_headers(response, &etag, Some(coding)))
}

/// How caches keep a report: stored, but revalidated at each use. A report is derived, and a
/// newer core may draw it otherwise (its `ETag` names the core), so it is not `immutable` as the
/// table is; a revalidation is a 304 that costs the service no work.
const REPORT_CACHE_CONTROL: &str = "public, no-cache";

/// The headers of a report answer: its validator and caching (a 304 has no body, so no type or
/// coding).
fn report_headers(mut response: Response, etag: &str, coding: Option<Coding>) -> Response {
    let h = response.headers_mut();
    if let Some(coding) = coding {
        h.insert(header::CONTENT_TYPE, HeaderValue::from_static("image/svg+xml"));
        if let Some(encoding) = coding.content_encoding() {
            h.insert(header::CONTENT_ENCODING, HeaderValue::from_static(encoding));
        }
    }
    h.insert(header::ETAG, HeaderValue::from_str(etag).expect("ids are ASCII"));
    h.insert(header::VARY, HeaderValue::from_static("Accept-Encoding"));
    h.insert(header::CACHE_CONTROL, HeaderValue::from_static(REPORT_CACHE_CONTROL));
    response
}

/// An empty body of unannounced length, so that no `Content-Length: 0` is derived from it.
struct UnknownLength;

impl http_body::Body for UnknownLength {
    type Data = bytes::Bytes;
    type Error = std::convert::Infallible;

    fn poll_frame(
        self: std::pin::Pin<&mut Self>,
        _: &mut std::task::Context<'_>,
    ) -> std::task::Poll<Option<Result<http_body::Frame<Self::Data>, Self::Error>>> {
        std::task::Poll::Ready(None)
    }
}

/// What an `If-None-Match` matched.
#[derive(Debug, PartialEq, Eq)]
enum Precondition {
    /// This entity tag (weak comparison, as for GET): known to match before any lookup.
    Tag,
    /// `*`: matches once the report is known to exist.
    Any,
}

/// Whether `If-None-Match` names this entity tag, or is `*`.
fn if_none_match(headers: &HeaderMap, etag: &str) -> Option<Precondition> {
    let tags: Vec<&str> = headers
        .get_all(header::IF_NONE_MATCH)
        .iter()
        .filter_map(|v| v.to_str().ok())
        .flat_map(|v| v.split(','))
        .map(str::trim)
        .collect();
    if tags.iter().any(|tag| tag.strip_prefix("W/").unwrap_or(tag) == etag) {
        Some(Precondition::Tag)
    } else if tags.contains(&"*") {
        Some(Precondition::Any)
    } else {
        None
    }
}

#[cfg(test)]
mod report_header_tests {
    use super::*;

    fn with(name: header::HeaderName, value: &'static str) -> HeaderMap {
        let mut h = HeaderMap::new();
        h.insert(name, HeaderValue::from_static(value));
        h
    }

    #[test]
    fn if_none_match_compares_the_tag() {
        let tag = |v: &'static str, etag: &str| if_none_match(&with(header::IF_NONE_MATCH, v), etag);
        assert_eq!(tag("\"a\", \"b-gzip\"", "\"b-gzip\""), Some(Precondition::Tag));
        assert_eq!(tag("W/\"b\"", "\"b\""), Some(Precondition::Tag));
        assert_eq!(tag("\"b\"", "\"b-gzip\""), None);
        assert_eq!(tag("*", "\"b\""), Some(Precondition::Any));
        assert_eq!(if_none_match(&HeaderMap::new(), "\"b\""), None);
    }
}

#[cfg(test)]
mod refusal_tests {
    use super::*;
    use serde_json::json;

    /// An infeasibility as an older version stored it: no `margin`, no `refutation`.
    fn stored_before_refutations() -> &'static str {
        r#"{"failed":[{"condition":"lemma2_input_limit","reason":"no X"}],
            "nearest_feasible":{"sigma_squared":11.6,"decay_rate":0.03},"solver_runs":[]}"#
    }

    fn refutation() -> pdc_core::Refutation {
        serde_json::from_value(json!({
            "kind": "sigma_squared_bound", "statement": "s", "margin": "1/1000000",
            "sigma_squared_lower_bound": 11.5, "bound": "23/2", "method": "m",
            "conditions": {"premises": [], "decay_rate": 0.05, "initial_error": [0.01, -0.02, -0.78],
                "ellipsoid_box": null, "x_floor": "1/1000000"},
            "dual": {"x_floor": [], "lemma1": []}
        }))
        .unwrap()
    }

    #[test]
    fn an_answer_stored_without_a_refutation_parses_and_is_not_served() {
        let old: Infeasibility = serde_json::from_str(stored_before_refutations()).unwrap();
        assert_eq!(old.margin, "1/1000000", "the margin defaults to the certificate's");
        assert!(old.refutation.is_none());
        assert!(!servable(&old), "it proves nothing: solved again");
        let answer = ApiError::Infeasible(Box::new(old.clone()));
        assert!(to_remember(&answer).is_none(), "nor is it remembered");
        let proven = Infeasibility { refutation: Some(refutation()), ..old };
        assert!(servable(&proven));
        let answer = ApiError::Infeasible(Box::new(proven.clone()));
        assert_eq!(to_remember(&answer), Some(&proven), "a proven answer is remembered");
        let body = serde_json::to_value(answer.problem()).unwrap();
        assert_eq!(body["type"], "urn:pdc-gains:problem:infeasible");
        assert_eq!(body["margin"], "1/1000000");
        assert_eq!(body["refutation"]["bound"], "23/2");
        assert_eq!(body["failed"][0]["condition"], "lemma2_input_limit");
        assert!(body["detail"].as_str().unwrap().contains(": s (re-check `refutation`)"), "{body}");
    }

    #[test]
    fn an_undecided_refusal_is_its_own_problem_and_never_remembered() {
        let undecided = pdc_core::Undecided {
            reason: "no method converged".into(),
            tried: vec!["clarabel: max iterations".into(), "exact proof: failed".into()],
            solver_runs: vec![],
        };
        let answer = refused(Refusal::Undecided(Box::new(undecided)));
        assert!(matches!(answer, ApiError::Undecided(_)));
        assert!(to_remember(&answer).is_none(), "an undecided answer is never remembered");
        assert_eq!(answer.status(), StatusCode::UNPROCESSABLE_ENTITY);
        let body = serde_json::to_value(answer.problem()).unwrap();
        assert_eq!(body["type"], "urn:pdc-gains:problem:undecided");
        assert_eq!(body["reason"], "no method converged");
        assert_eq!(body["tried"][1], "exact proof: failed");
        assert_eq!(body["solver_runs"], json!([]));
        for absent in ["failed", "refutation", "margin", "nearest_feasible"] {
            assert!(body.get(absent).is_none(), "an undecided body has no {absent}: {body}");
        }
        assert!(body["detail"].as_str().unwrap().starts_with("undecided: "), "{body}");
    }
}
