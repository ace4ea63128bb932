//! `sqlx::migrate!` embeds `migrations/` at compile time; cargo does not
//! watch that folder by itself, so a new migration would be left out of an
//! incremental build without this.
fn main() {
    println!("cargo:rerun-if-changed=../migrations");
}
