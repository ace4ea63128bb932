//! Compiles `cograph/v1/*.proto` with protox (pure Rust), so no `protoc`
//! install is needed anywhere.

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let protos = ["cograph/v1/graph.proto", "cograph/v1/map_service.proto"];
    for p in &protos {
        println!("cargo:rerun-if-changed={p}");
    }
    let fds = protox::compile(protos, ["."])?;
    let grpc = std::env::var_os("CARGO_FEATURE_GRPC").is_some();
    tonic_prost_build::configure()
        .build_client(grpc)
        .build_server(grpc)
        .compile_fds(fds)?;
    Ok(())
}
