//! The API as outside tools see it: the OpenAPI document passes a spec
//! validator (openapi-spec-validator), and a property-based tester driven
//! by it (schemathesis) finds no server error, no response that contradicts
//! the schema and no undocumented status, with auth off and on. Both are
//! installed by `scripts/test-setup`. `COGRAPH_API_EXAMPLES` (default 50)
//! sets schemathesis' examples per operation and phase.

use cograph_core::wire::api::{Role, TokenRequest};
use cograph_server::ServiceConfig;
use cograph_tests::{TestServer, run_external};
use tokio::process::Command;

const SETUP: &str = "scripts/test-setup installs schemathesis and openapi-spec-validator (pip)";

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_document_validates_and_the_api_keeps_to_it() {
    let examples = std::env::var("COGRAPH_API_EXAMPLES").unwrap_or_else(|_| "50".into());
    for auth in [false, true] {
        let dir = tempfile::tempdir().unwrap();
        let db = dir.path().join("c.db");
        let config = ServiceConfig {
            auth,
            ..ServiceConfig::default()
        };
        let server = TestServer::start(&db, config).await;
        let token = if auth {
            let store = cograph_tests::open_store(&db).await;
            let req = TokenRequest {
                role: Role::Admin,
                robot: None,
                label: "conformance".into(),
                maps: Vec::new(),
            };
            let t = cograph_server::auth::create_token(&store, req)
                .await
                .unwrap()
                .token;
            store.close().await;
            Some(t)
        } else {
            None
        };
        let url = format!("{}/openapi.json", server.http_url);
        let doc = reqwest::get(&url).await.unwrap().bytes().await.unwrap();
        let file = dir.path().join("openapi.json");
        std::fs::write(&file, &doc).unwrap();
        let mut validator = Command::new("python3");
        validator.args(["-m", "openapi_spec_validator"]).arg(&file);
        let out = run_external(validator, SETUP).await;
        assert!(out.contains("OK"), "{out}");

        // Through python3, as the validator: the same interpreter pip
        // installed into, whatever is on PATH.
        let mut st = Command::new("python3");
        st.args(["-c", "import sys; from schemathesis.cli import schemathesis; sys.argv[0] = 'schemathesis'; schemathesis()"])
            .args(["run", &url, "--checks", "all"])
            // Those two want the schema to say every semantic rule (a
            // robot's seq, the feature dimension), which a schema cannot.
            .args(["--exclude-checks", "negative_data_rejection,positive_data_acceptance"])
            // The change feed streams until the client leaves (each map's).
            .args(["--exclude-path", "/v1/events"])
            .args(["--exclude-path", "/v1/maps/{map}/events"])
            .args(["--max-examples", &examples, "--seed", "1", "--request-timeout", "10"])
            .env("NO_COLOR", "1")
            .current_dir(dir.path());
        if cograph_tests::store::postgres().is_some() {
            // A backup is a SQLite file's: on PostgreSQL it is 501 by
            // design (documented), which schemathesis counts as a server
            // error. tests/e2e/postgres.rs checks that answer.
            st.args(["--exclude-path", "/v1/backup"])
                .args(["--exclude-path", "/v1/maps/{map}/backup"]);
        }
        if let Some(t) = &token {
            st.args(["-H", &format!("Authorization: Bearer {t}")]);
        }
        let out = run_external(st, SETUP).await;
        let generated = out
            .lines()
            .map(str::trim)
            .find(|l| l.starts_with(|c: char| c.is_ascii_digit()) && l.contains(" generated"))
            .unwrap_or_default()
            .to_owned();
        assert!(
            generated.contains("passed") && !generated.contains("failed"),
            "{out}"
        );
        eprintln!("schemathesis, auth {auth}: {generated}");
        server.stop().await;
    }
}
