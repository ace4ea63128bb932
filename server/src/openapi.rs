//! The OpenAPI 3.1 document at `/openapi.json`: the routes' own
//! `#[utoipa::path]` attributes (collected by `rest::api`), completed here
//! with what holds for every route alike, so that no route can forget it:
//!
//! - open routes (the web page, its files, `/healthz`) need no token, every
//!   other route the bearer token; with auth off the document asks for none;
//! - every status a route can answer is listed: 401 and 403 where a token
//!   is checked, 408 (the request timeout) everywhere, 400 where there are
//!   query parameters, 422 where a robot name is in the path;
//! - every response has a description.

use utoipa::OpenApi;
use utoipa::openapi::path::Operation;
use utoipa::openapi::security::{HttpAuthScheme, HttpBuilder, SecurityRequirement, SecurityScheme};
use utoipa::openapi::{Content, OpenApi as Document, Ref, RefOr, Response};

/// Paths anyone may read, with or without auth.
pub const OPEN_PATHS: [&str; 3] = ["/", "/assets/{file}", "/healthz"];

#[derive(OpenApi)]
#[openapi(
    info(
        title = "cograph",
        description = "A map service for robot teams: robots upload graph deltas, the service merges them into one global open-vocabulary scene graph and answers queries."
    ),
    components(schemas(cograph_core::wire::api::ErrorBody)),
    tags(
        (name = "robots", description = "Uploads and robot graphs"),
        (name = "tokens", description = "Access tokens (admin)"),
        (name = "map", description = "The global map, its changes and queries"),
        (name = "maps", description = "The maps of the deployment: each route of a map is served under `/v1` for the map `default` and under `/v1/maps/{map}` for every map"),
        (name = "service", description = "Health, facts and metrics"),
        (name = "web", description = "The web map")
    )
)]
struct ApiDoc;

/// The document's head (info, tags), before the routes are added.
pub fn head() -> Document {
    let mut doc = ApiDoc::openapi();
    doc.info.version = env!("CARGO_PKG_VERSION").into();
    doc
}

/// Completes `doc`, which lists the routes, for a service with auth on or
/// off: the document as served.
pub fn complete(mut doc: Document, auth: bool) -> serde_json::Value {
    complete_operations(&mut doc, auth);
    // utoipa writes a u32 as `int32` (which stops at 2^31 - 1), so the
    // served form is fixed as JSON (utoipa cannot read its own back).
    let mut json = serde_json::to_value(&doc).unwrap_or_default();
    unsigned_integers(&mut json);
    json
}

fn complete_operations(doc: &mut Document, auth: bool) {
    if auth {
        let scheme = HttpBuilder::new().scheme(HttpAuthScheme::Bearer).build();
        doc.components
            .get_or_insert_with(Default::default)
            .add_security_scheme("bearer", SecurityScheme::Http(scheme));
        doc.security = Some(vec![SecurityRequirement::new(
            "bearer",
            Vec::<String>::new(),
        )]);
    }
    for (path, item) in doc.paths.paths.iter_mut() {
        let open = OPEN_PATHS.contains(&path.as_str());
        let robot_in_path = path.contains("{robot}");
        let in_map = path.starts_with(&format!("{}/", crate::rest::MAP_PREFIX));
        for op in [
            &mut item.get,
            &mut item.post,
            &mut item.put,
            &mut item.delete,
            &mut item.patch,
        ]
        .into_iter()
        .flatten()
        {
            if in_map {
                map_operation(op);
            }
            complete_operation(op, open, auth, robot_in_path);
        }
    }
}

// A map's route under `/v1/maps/{map}`: the `map` parameter, an
// operation id of its own (the route under `/v1` has the plain one), and
// the answers for a map not made or a bad name.
fn map_operation(op: &mut Operation) {
    use utoipa::openapi::path::{ParameterBuilder, ParameterIn};
    use utoipa::openapi::schema::{ObjectBuilder, Type};
    let map = ParameterBuilder::new()
        .name("map")
        .parameter_in(ParameterIn::Path)
        .required(utoipa::openapi::Required::True)
        .description(Some(
            "The map's name (`default`: the map of the routes under `/v1`)",
        ))
        .schema(Some(
            ObjectBuilder::new()
                .schema_type(Type::String)
                .pattern(Some("^[a-z0-9][a-z0-9_-]{0,58}$")),
        ))
        .build();
    op.parameters
        .get_or_insert_with(Vec::new)
        .insert(0, RefOr::T(map));
    if let Some(id) = &mut op.operation_id {
        id.push_str("_in_map");
    }
    let mut add = |status: &str, description: &str| {
        op.responses
            .responses
            .entry(status.into())
            .or_insert_with(|| RefOr::T(error_response(description)));
    };
    add(
        "404",
        "No map of that name (`PUT /v1/maps/{map}` makes one)",
    );
    add("422", "Not a valid map name (1 to 59 of `[a-z0-9_-]`)");
}

fn complete_operation(op: &mut Operation, open: bool, auth: bool, robot_in_path: bool) {
    if open {
        // An empty list: no token needed, whatever the document's default.
        op.security = Some(Vec::new());
    }
    let has_query = op.parameters.iter().flatten().any(|p| match p {
        RefOr::T(p) => matches!(p.parameter_in, utoipa::openapi::path::ParameterIn::Query),
        RefOr::Ref(_) => false,
    });
    let mut add = |status: &str, description: &str| {
        op.responses
            .responses
            .entry(status.into())
            .or_insert_with(|| RefOr::T(error_response(description)));
    };
    if !open {
        if auth {
            add("401", "No token, or an unknown or revoked one");
        }
        add(
            "403",
            "A token of the wrong role or robot (with auth off: managing tokens)",
        );
    }
    add("408", "The request took longer than `request_timeout_ms`");
    if has_query {
        add("400", "Bad query parameters");
    }
    if robot_in_path {
        add("422", "Not a valid robot name (1 to 64 of `[A-Za-z0-9_-]`)");
    }
    for (status, response) in op.responses.responses.iter_mut() {
        if let RefOr::T(r) = response
            && r.description.is_empty()
        {
            r.description = default_description(status);
        }
    }
}

// A u32 comes out of utoipa as `int32` with minimum 0, a u64 or usize as
// `int64`: say the true range instead (0 to 2^32 - 1 for u32; no format for
// u64, whose top half int64 lacks). One walk over every nesting of schemas.
fn unsigned_integers(v: &mut serde_json::Value) {
    match v {
        serde_json::Value::Object(m) => {
            let unsigned = m.get("type").and_then(|t| t.as_str()) == Some("integer")
                && m.get("minimum").and_then(|x| x.as_f64()) == Some(0.0);
            if unsigned {
                match m.get("format").and_then(|f| f.as_str()) {
                    Some("int32") => {
                        m.remove("format");
                        m.insert("maximum".into(), u32::MAX.into());
                    }
                    Some("int64") => {
                        m.remove("format");
                    }
                    _ => {}
                }
            }
            m.values_mut().for_each(unsigned_integers);
        }
        serde_json::Value::Array(a) => a.iter_mut().for_each(unsigned_integers),
        _ => {}
    }
}

// A response with the JSON error body.
fn error_response(description: &str) -> Response {
    let mut r = Response::new(description);
    r.content.insert(
        "application/json".into(),
        RefOr::T(Content::new(Some(Ref::from_schema_name("ErrorBody")))),
    );
    r
}

// The reason phrase of a status, for a response documented without one.
fn default_description(status: &str) -> String {
    status
        .parse::<u16>()
        .ok()
        .and_then(|s| axum::http::StatusCode::from_u16(s).ok())
        .and_then(|s| s.canonical_reason())
        .unwrap_or("The answer")
        .into()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn doc(auth: bool) -> serde_json::Value {
        crate::rest::document(auth)
    }

    #[test]
    fn every_response_is_described_and_open_routes_need_no_token() {
        for auth in [false, true] {
            let d = doc(auth);
            for (path, item) in d["paths"].as_object().unwrap() {
                for (method, op) in item.as_object().unwrap() {
                    for (status, r) in op["responses"].as_object().unwrap() {
                        let text = r["description"].as_str().unwrap_or("");
                        assert!(!text.is_empty(), "{method} {path} {status}");
                    }
                    let open = OPEN_PATHS.contains(&path.as_str());
                    assert_eq!(
                        op["security"].as_array().is_some_and(|s| s.is_empty()),
                        open,
                        "{method} {path}"
                    );
                    if !open && auth {
                        assert!(op["responses"].get("401").is_some(), "{method} {path}");
                    }
                }
            }
            assert_eq!(d["security"].is_array(), auth);
        }
    }

    #[test]
    fn unsigned_fields_are_not_int32_and_robot_names_carry_the_pattern() {
        let d = doc(true);
        let schemas = &d["components"]["schemas"];
        // A u32 is 0 to 2^32 - 1, not int32 (which stops at 2^31 - 1).
        let fingerprint = &schemas["CodecInfo"]["properties"]["fingerprint"];
        assert!(fingerprint.get("format").is_none(), "{fingerprint}");
        assert_eq!(fingerprint["maximum"], u32::MAX, "{fingerprint}");
        let text = d.to_string();
        for r in text.split("\"$ref\":\"").skip(1) {
            let name = r.split('"').next().unwrap();
            let name = name.trim_start_matches("#/components/schemas/");
            assert!(
                schemas.get(name).is_some(),
                "a $ref to a missing schema {name}"
            );
        }
        assert_eq!(schemas["RobotName"]["pattern"], "^[A-Za-z0-9_-]{1,64}$");
        for (schema, field) in [
            ("JsonDelta", "robot"),
            ("UploadReceipt", "robot"),
            ("QueryRequest", "robot"),
            ("TokenRequest", "robot"),
        ] {
            let f = schemas[schema]["properties"][field].to_string();
            assert!(
                f.contains("#/components/schemas/RobotName"),
                "{schema}.{field}: {f}"
            );
        }
        let upload = &d["paths"]["/v1/robots/{robot}/deltas"]["post"];
        assert!(upload["parameters"][0].to_string().contains("RobotName"));
        for status in [
            "200", "400", "401", "403", "409", "413", "415", "422", "429", "503",
        ] {
            assert!(upload["responses"].get(status).is_some(), "upload {status}");
        }
    }
}
