//! A discriminator service inside the test's own process on a loopback port — the one harness
//! the service's tests and its clients' tests (learner, cross-crate) start it with. Behind the
//! `test-util` feature; the binaries do not build it.

use crate::{Discriminator, ServiceError, ServiceSettings, serve};
use pegmarl_core::config::RunConfig;
use pegmarl_core::demo::{DemoSet, bfs_demo_set};
use std::net::SocketAddr;
use tokio::sync::oneshot;
use tokio::task::JoinHandle;

/// A running in-process service; [`LocalService::stop`] shuts it down gracefully.
#[derive(Debug)]
pub struct LocalService {
    /// Where it listens.
    pub addr: SocketAddr,
    stop: Option<oneshot::Sender<()>>,
    task: Option<JoinHandle<Result<(), ServiceError>>>,
}

impl LocalService {
    /// Serves `demos` with `settings` on `127.0.0.1:0`.
    pub async fn start(settings: ServiceSettings, demos: DemoSet) -> LocalService {
        Self::start_on(settings, demos, "127.0.0.1:0").await
    }

    /// Serves `demos` with `settings` on `addr` (e.g. the address of a service a test stopped).
    pub async fn start_on(settings: ServiceSettings, demos: DemoSet, addr: &str) -> LocalService {
        let listener = tokio::net::TcpListener::bind(addr)
            .await
            .expect("bind the test service");
        let addr = listener.local_addr().expect("a bound address");
        let discriminator = Discriminator::new(settings, demos).expect("a valid test service");
        let (tx, rx) = oneshot::channel::<()>();
        // The listener is bound before the server task runs, so a client's connection is
        // accepted as soon as the server polls it: no retry or sleep needed.
        let task = tokio::spawn(serve(discriminator, listener, async {
            let _ = rx.await;
        }));
        LocalService {
            addr,
            stop: Some(tx),
            task: Some(task),
        }
    }

    /// The service of `config` with `episodes` BFS-expert episodes per agent, on `addr`.
    pub async fn bfs(config: &RunConfig, episodes: usize, addr: &str) -> LocalService {
        let demos = bfs_demo_set(&config.scenario, episodes, 1).expect("BFS demonstrations");
        Self::start_on(ServiceSettings::from_run_config(config), demos, addr).await
    }

    /// `http://ADDR`, what clients connect to.
    pub fn endpoint(&self) -> String {
        format!("http://{}", self.addr)
    }

    /// Stops the server gracefully and waits for it (including its shutdown checkpoint).
    pub async fn stop(mut self) {
        if let Some(tx) = self.stop.take() {
            let _ = tx.send(());
        }
        if let Some(task) = self.task.take() {
            task.await
                .expect("the service task")
                .expect("the service stops cleanly");
        }
    }
}
