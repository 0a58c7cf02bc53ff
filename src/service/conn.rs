//! The connections of the service: accepted up to a cap (below the descriptor limit),
//! each served by hyper's HTTP/1 with a header-read timeout, its requests in flight
//! tracked; at the cap the connection idle the longest is closed to make room; at shutdown
//! every connection is asked to finish and those still open after a grace are closed.
//!
//! hyper starts the header-read timer when a connection begins to wait for a request's
//! head: the same limit bounds a half-sent head and an idle keep-alive connection.
//!
//! At shutdown a connection with no request in flight (idle, or its head not yet whole)
//! is closed at once; one with a request in flight gets its answer, within the grace.

use super::error::{ApiError, ErrorCode};
use axum::Router;
use axum::body::Body;
use hyper_util::rt::{TokioIo, TokioTimer};
use std::collections::HashMap;
use std::pin::Pin;
use std::sync::atomic::{AtomicBool, AtomicU64, AtomicUsize, Ordering};
use std::sync::{Arc, Mutex};
use std::task::{Context, Poll};
use std::time::{Duration, Instant};
use tokio::net::{TcpListener, TcpStream};
use tokio::sync::{Notify, Semaphore, watch};

/// How the service treats connections; each configurable on `flexid serve`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ConnLimits {
    /// Most connections open at once (`None`: from the descriptor limit at start).
    pub max_connections: Option<usize>,
    /// Longest a connection may wait for a complete request head [s]: a half-sent head,
    /// or an idle keep-alive connection between two requests.
    pub header_timeout_s: f64,
    /// Longest the connections may take to finish at shutdown [s]; then they are closed
    /// and the final snapshots taken.
    pub shutdown_grace_s: f64,
}

impl Default for ConnLimits {
    fn default() -> Self {
        Self {
            max_connections: None,
            header_timeout_s: 10.0,
            shutdown_grace_s: 3.0,
        }
    }
}

/// Descriptors kept for the store, the log and the blocking pool.
const RESERVED_FDS: u64 = 64;

/// Raises the soft limit of open descriptors to the hard limit and returns the connection
/// cap that leaves [`RESERVED_FDS`] free (at least 16).
pub fn connection_cap(configured: Option<usize>) -> usize {
    let limit = match rlimit::increase_nofile_limit(u64::MAX) {
        Ok(n) => n,
        Err(e) => {
            tracing::warn!(error = %e, "cannot raise the descriptor limit");
            rlimit::getrlimit(rlimit::Resource::NOFILE).map_or(1024, |(soft, _)| soft)
        }
    };
    let fit = limit.saturating_sub(RESERVED_FDS).max(16) as usize;
    match configured {
        Some(n) if n <= fit => n,
        Some(n) => {
            tracing::warn!(
                asked = n,
                cap = fit,
                "--max-connections above what the descriptor limit allows; capped"
            );
            fit
        }
        None => fit,
    }
}

/// One connection as the registry sees it.
struct Tracked {
    /// Requests whose answer is not yet sent whole.
    active: AtomicUsize,
    /// Since when it has had no request in flight.
    idle_since: Mutex<Instant>,
    /// Set when it was chosen to be closed.
    evicted: AtomicBool,
    close: Notify,
}

impl Tracked {
    fn new() -> Self {
        Self {
            active: AtomicUsize::new(0),
            idle_since: Mutex::new(Instant::now()),
            evicted: AtomicBool::new(false),
            close: Notify::new(),
        }
    }
}

/// A request in flight: counted until its answer's body is dropped (sent or abandoned).
struct InFlight(Arc<Tracked>);

impl InFlight {
    fn new(t: Arc<Tracked>) -> Self {
        t.active.fetch_add(1, Ordering::AcqRel);
        Self(t)
    }
}

impl Drop for InFlight {
    fn drop(&mut self) {
        if self.0.active.fetch_sub(1, Ordering::AcqRel) == 1
            && let Ok(mut t) = self.0.idle_since.lock()
        {
            *t = Instant::now();
        }
    }
}

/// An answer's body that keeps its request counted in flight until it is dropped.
struct CountedBody {
    inner: Body,
    _in_flight: InFlight,
}

impl http_body::Body for CountedBody {
    type Data = axum::body::Bytes;
    type Error = axum::Error;

    fn poll_frame(
        mut self: Pin<&mut Self>,
        cx: &mut Context<'_>,
    ) -> Poll<Option<Result<http_body::Frame<Self::Data>, Self::Error>>> {
        Pin::new(&mut self.inner).poll_frame(cx)
    }

    fn is_end_stream(&self) -> bool {
        self.inner.is_end_stream()
    }

    fn size_hint(&self) -> http_body::SizeHint {
        self.inner.size_hint()
    }
}

#[derive(Default)]
struct Registry {
    conns: Mutex<HashMap<u64, Arc<Tracked>>>,
    next: AtomicU64,
}

impl Registry {
    fn add(&self) -> (u64, Arc<Tracked>) {
        let id = self.next.fetch_add(1, Ordering::Relaxed);
        let t = Arc::new(Tracked::new());
        if let Ok(mut c) = self.conns.lock() {
            c.insert(id, t.clone());
        }
        (id, t)
    }

    fn remove(&self, id: u64) {
        if let Ok(mut c) = self.conns.lock() {
            c.remove(&id);
        }
    }

    /// Closes the connection idle the longest; `false` when every one has a request in
    /// flight.
    fn evict_idle(&self) -> bool {
        let Ok(conns) = self.conns.lock() else {
            return false;
        };
        let victim = conns
            .values()
            .filter(|c| c.active.load(Ordering::Acquire) == 0 && !c.evicted.load(Ordering::Acquire))
            .min_by_key(|c| {
                c.idle_since
                    .lock()
                    .map(|t| *t)
                    .unwrap_or_else(|_| Instant::now())
            });
        match victim {
            Some(v) => {
                v.evicted.store(true, Ordering::Release);
                v.close.notify_one();
                true
            }
            None => false,
        }
    }
}

/// Answers 503 `too_many_connections` on a connection beyond the cap and closes it.
fn refuse(mut stream: TcpStream, cap: usize) {
    tokio::spawn(async move {
        use tokio::io::AsyncWriteExt;
        let e = ApiError::new(
            ErrorCode::TooManyConnections,
            format!(
                "the service has {cap} connections open, each with a request in flight (--max-connections); retry later"
            ),
        );
        let body = serde_json::to_string(&e).unwrap_or_default();
        let head = format!(
            "HTTP/1.1 503 Service Unavailable\r\ncontent-type: application/json\r\ncontent-length: {}\r\nretry-after: 1\r\nconnection: close\r\n\r\n",
            body.len()
        );
        let _ = tokio::time::timeout(Duration::from_secs(1), async {
            stream.write_all(head.as_bytes()).await?;
            stream.write_all(body.as_bytes()).await?;
            stream.shutdown().await
        })
        .await;
    });
}

/// Serves `app` on `listener` until `shutdown` completes; returns once every connection
/// has finished or was closed after the grace.
pub async fn serve(
    listener: TcpListener,
    app: Router,
    limits: ConnLimits,
    shutdown: impl std::future::Future<Output = ()> + Send + 'static,
) {
    let cap = connection_cap(limits.max_connections);
    tracing::info!(
        max_connections = cap,
        header_timeout_s = limits.header_timeout_s,
        "accepting connections"
    );
    let permits = Arc::new(Semaphore::new(cap));
    let registry = Arc::new(Registry::default());
    let (stop_tx, stop_rx) = watch::channel(false);
    let header_timeout = Duration::from_secs_f64(limits.header_timeout_s);
    let grace = Duration::from_secs_f64(limits.shutdown_grace_s);
    tokio::pin!(shutdown);
    let mut accept_errors = 0u64;
    loop {
        let accepted = tokio::select! {
            a = listener.accept() => a,
            _ = &mut shutdown => break,
        };
        let stream = match accepted {
            Ok((s, _)) => s,
            Err(e) => {
                // Out of descriptors (EMFILE) and the like: log now and then, let the
                // header timeouts and evictions free some, and go on.
                if accept_errors.is_multiple_of(100) {
                    tracing::warn!(error = %e, "accept failed");
                }
                accept_errors += 1;
                registry.evict_idle();
                tokio::time::sleep(Duration::from_millis(20)).await;
                continue;
            }
        };
        let permit = match permits.clone().try_acquire_owned() {
            Ok(p) => p,
            Err(_) => {
                let freed = registry.evict_idle()
                    && matches!(
                        tokio::time::timeout(
                            Duration::from_millis(500),
                            permits.clone().acquire_owned()
                        )
                        .await,
                        Ok(Ok(_))
                    );
                match freed {
                    true => match permits.clone().try_acquire_owned() {
                        Ok(p) => p,
                        Err(_) => {
                            refuse(stream, cap);
                            continue;
                        }
                    },
                    false => {
                        refuse(stream, cap);
                        continue;
                    }
                }
            }
        };
        let _ = stream.set_nodelay(true);
        let (id, tracked) = registry.add();
        let (app, registry, mut stop) = (app.clone(), registry.clone(), stop_rx.clone());
        tokio::spawn(async move {
            let _permit = permit;
            let service = {
                let tracked = tracked.clone();
                let inner = hyper_util::service::TowerToHyperService::new(app);
                hyper::service::service_fn(move |req: hyper::Request<hyper::body::Incoming>| {
                    let in_flight = InFlight::new(tracked.clone());
                    let answer = hyper::service::Service::call(&inner, req);
                    async move {
                        let r = answer.await?;
                        Ok::<_, std::convert::Infallible>(r.map(|b| {
                            Body::new(CountedBody {
                                inner: b,
                                _in_flight: in_flight,
                            })
                        }))
                    }
                })
            };
            let mut builder = hyper::server::conn::http1::Builder::new();
            builder
                .timer(TokioTimer::new())
                .header_read_timeout(header_timeout)
                .keep_alive(true);
            let conn = builder
                .serve_connection(TokioIo::new(stream), service)
                .with_upgrades();
            tokio::pin!(conn);
            tokio::select! {
                _ = conn.as_mut() => {}
                _ = tracked.close.notified() => {}
                _ = async { let _ = stop.wait_for(|s| *s).await; } => {
                    // Idle, or a head not yet whole: nothing to finish, closed now. A
                    // request in flight gets its answer (then the connection closes),
                    // within the grace.
                    if tracked.active.load(Ordering::Acquire) > 0 {
                        conn.as_mut().graceful_shutdown();
                        let _ = tokio::time::timeout(grace, conn.as_mut()).await;
                    }
                }
            }
            registry.remove(id);
        });
    }
    drop(listener);
    stop_tx.send_replace(true);
    // Every connection returns its permit when it ends (at the latest after the grace).
    let all = u32::try_from(cap).unwrap_or(u32::MAX);
    if tokio::time::timeout(grace + Duration::from_secs(1), permits.acquire_many(all))
        .await
        .is_err()
    {
        tracing::warn!("connections still open after the shutdown grace; going on");
    }
}
