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
//!
//! A head hyper itself refuses (beyond its read buffer, some 400 KB; more than 100 header
//! fields; a target over 64 KB; one that does not parse) gets hyper's automatic answer,
//! a bare status line with no body: [`Refusals`] gives it the API's JSON error body on
//! its way to the socket.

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

/// The socket as hyper sees it. What hyper writes passes through, except its automatic
/// answer to a request head it could not take: a head alone, status 400, 414 or 431,
/// `content-length: 0` and no content type, which only hyper writes (every answer of the
/// service's own has a body and its type), after which hyper closes the connection. That
/// answer is replaced by the same status with the API's JSON error body; then the socket
/// is shut for writing and what the client still sends (the rest of a huge head) is read
/// away, for at most [`Refusals::DRAIN`] or [`Refusals::DRAIN_BYTES`], so that the client
/// reads the answer rather than a reset.
struct Refusals {
    inner: TcpStream,
    /// The JSON answer that replaced hyper's and how much of it is written.
    answer: Option<(Vec<u8>, usize)>,
    /// Answered and shut for writing: reading the rest away until this deadline.
    draining: Option<(Pin<Box<tokio::time::Sleep>>, u64)>,
    /// Done: nothing more is read or written.
    done: bool,
}

impl Refusals {
    /// The longest the rest of a refused head is read away.
    const DRAIN: Duration = Duration::from_secs(2);
    /// The most bytes of it read away.
    const DRAIN_BYTES: u64 = 16 << 20;

    fn new(inner: TcpStream) -> Self {
        Self {
            inner,
            answer: None,
            draining: None,
            done: false,
        }
    }

    /// The JSON answer for `buf` when it is hyper's automatic answer to a refused head.
    fn replacement(buf: &[u8]) -> Option<Vec<u8>> {
        if !buf.starts_with(b"HTTP/1.") || buf.len() < 12 || buf.len() > 1024 {
            return None;
        }
        // The head alone, and all of it.
        let end = buf.windows(4).position(|w| w == b"\r\n\r\n")?;
        if end + 4 != buf.len() {
            return None;
        }
        let head = String::from_utf8_lossy(&buf[..end]).to_ascii_lowercase();
        if !head.contains("\r\ncontent-length: 0") || head.contains("\r\ncontent-type:") {
            return None;
        }
        let e = match &buf[9..12] {
            b"431" => ApiError::new(
                ErrorCode::HeadersTooLarge,
                format!(
                    "the request head is too large to read (over some 400 KB, or more than 100 \
                     header fields); at most {} bytes of header fields are answered",
                    super::api::MAX_HEADER_BYTES
                ),
            ),
            b"414" => ApiError::new(
                ErrorCode::UriTooLong,
                format!(
                    "the request target is too long to read; at most {} bytes",
                    super::api::MAX_URI_BYTES
                ),
            ),
            b"400" => ApiError::bad_request("the request head does not parse as HTTP/1.1"),
            _ => return None,
        };
        let body = serde_json::to_string(&e).ok()?;
        let mut out = format!(
            "HTTP/1.1 {} {}\r\ncontent-type: application/json\r\ncontent-length: {}\r\nconnection: close\r\n\r\n",
            e.status.as_u16(),
            e.status.canonical_reason().unwrap_or(""),
            body.len()
        )
        .into_bytes();
        out.extend_from_slice(body.as_bytes());
        Some(out)
    }

    /// Writes the replacing answer, shuts the socket for writing and reads the rest away:
    /// `Ready` once done (or at once when no answer was replaced).
    fn poll_answer(&mut self, cx: &mut Context<'_>) -> Poll<std::io::Result<()>> {
        use tokio::io::{AsyncRead, AsyncWrite};
        if self.done {
            return Poll::Ready(Ok(()));
        }
        let Some((answer, written)) = &mut self.answer else {
            return Poll::Ready(Ok(()));
        };
        while *written < answer.len() {
            match Pin::new(&mut self.inner).poll_write(cx, &answer[*written..]) {
                Poll::Ready(Ok(0)) | Poll::Ready(Err(_)) => {
                    self.done = true;
                    return Poll::Ready(Ok(()));
                }
                Poll::Ready(Ok(n)) => *written += n,
                Poll::Pending => return Poll::Pending,
            }
        }
        if self.draining.is_none() {
            match Pin::new(&mut self.inner).poll_shutdown(cx) {
                Poll::Pending => return Poll::Pending,
                Poll::Ready(Err(_)) => {
                    self.done = true;
                    return Poll::Ready(Ok(()));
                }
                Poll::Ready(Ok(())) => {}
            }
            self.draining = Some((Box::pin(tokio::time::sleep(Self::DRAIN)), 0));
        }
        let Some((deadline, read)) = &mut self.draining else {
            return Poll::Ready(Ok(()));
        };
        let mut scratch = [0u8; 16 * 1024];
        loop {
            if deadline.as_mut().poll(cx).is_ready() || *read > Self::DRAIN_BYTES {
                break;
            }
            let mut buf = tokio::io::ReadBuf::new(&mut scratch);
            match Pin::new(&mut self.inner).poll_read(cx, &mut buf) {
                Poll::Pending => return Poll::Pending,
                Poll::Ready(Ok(())) if buf.filled().is_empty() => break,
                Poll::Ready(Ok(())) => *read += buf.filled().len() as u64,
                Poll::Ready(Err(_)) => break,
            }
        }
        self.done = true;
        Poll::Ready(Ok(()))
    }
}

impl tokio::io::AsyncRead for Refusals {
    fn poll_read(
        mut self: Pin<&mut Self>,
        cx: &mut Context<'_>,
        buf: &mut tokio::io::ReadBuf<'_>,
    ) -> Poll<std::io::Result<()>> {
        if self.answer.is_some() {
            // Answered: hyper reads nothing more (the end of the stream).
            return Poll::Ready(Ok(()));
        }
        Pin::new(&mut self.inner).poll_read(cx, buf)
    }
}

impl tokio::io::AsyncWrite for Refusals {
    fn poll_write(
        mut self: Pin<&mut Self>,
        cx: &mut Context<'_>,
        buf: &[u8],
    ) -> Poll<std::io::Result<usize>> {
        if self.answer.is_some() {
            return Poll::Ready(Ok(buf.len()));
        }
        if let Some(answer) = Self::replacement(buf) {
            self.answer = Some((answer, 0));
            return Poll::Ready(Ok(buf.len()));
        }
        Pin::new(&mut self.inner).poll_write(cx, buf)
    }

    fn poll_write_vectored(
        mut self: Pin<&mut Self>,
        cx: &mut Context<'_>,
        bufs: &[std::io::IoSlice<'_>],
    ) -> Poll<std::io::Result<usize>> {
        let all = bufs.iter().map(|b| b.len()).sum();
        if self.answer.is_some() {
            return Poll::Ready(Ok(all));
        }
        let mut filled = bufs.iter().filter(|b| !b.is_empty());
        if let (Some(first), None) = (filled.next(), filled.next())
            && let Some(answer) = Self::replacement(first)
        {
            self.answer = Some((answer, 0));
            return Poll::Ready(Ok(all));
        }
        Pin::new(&mut self.inner).poll_write_vectored(cx, bufs)
    }

    fn is_write_vectored(&self) -> bool {
        self.inner.is_write_vectored()
    }

    fn poll_flush(mut self: Pin<&mut Self>, cx: &mut Context<'_>) -> Poll<std::io::Result<()>> {
        if self.answer.is_some() {
            return self.poll_answer(cx);
        }
        Pin::new(&mut self.inner).poll_flush(cx)
    }

    fn poll_shutdown(mut self: Pin<&mut Self>, cx: &mut Context<'_>) -> Poll<std::io::Result<()>> {
        if self.answer.is_some() {
            return self.poll_answer(cx);
        }
        Pin::new(&mut self.inner).poll_shutdown(cx)
    }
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
                .serve_connection(TokioIo::new(Refusals::new(stream)), service)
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
