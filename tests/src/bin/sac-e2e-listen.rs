//! Test helper: a separate client process that subscribes to a key expression
//! (e.g. `sac/**`), prints `listening` once declared, and then lives until
//! killed. Tests stop it with SIGSTOP to play a client that froze while
//! subscribed to everything.

use std::io::Write;
use std::time::Duration;

#[tokio::main(flavor = "multi_thread", worker_threads = 2)]
async fn main() {
    let mut args = std::env::args().skip(1);
    let (endpoint, key) = (args.next().expect("endpoint"), args.next().expect("key expression"));
    let z = sac_e2e::client_session(&endpoint).await;
    let _sub = z
        .declare_subscriber(key)
        .callback(|_sample| {})
        .await
        .expect("subscriber");
    println!("listening");
    let _ = std::io::stdout().flush();
    loop {
        tokio::time::sleep(Duration::from_secs(3600)).await;
    }
}
