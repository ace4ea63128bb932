//! `sqlx::migrate!` embeds `migrations/sqlite/` and `migrations/postgres/`
//! at compile time; cargo does not watch those folders by itself, so a new
//! migration would be left out of an incremental build without this.
fn main() {
    println!("cargo:rerun-if-changed=../migrations/sqlite");
    println!("cargo:rerun-if-changed=../migrations/postgres");
}
