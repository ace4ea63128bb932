//! [`CappedListener`]: a TCP listener that holds at most N connections open
//! at once. Past the cap it stops accepting, so further clients wait in the
//! kernel's listen queue instead of each costing the service a task and
//! buffers. REST (axum's `Listener`) and gRPC (tonic's incoming stream) both
//! take it.

use std::io;
use std::net::SocketAddr;
use std::pin::Pin;
use std::sync::Arc;
use std::task::{Context, Poll};

use futures_util::Stream;
use tokio::io::{AsyncRead, AsyncWrite, ReadBuf};
use tokio::net::{TcpListener, TcpStream};
use tokio::sync::{OwnedSemaphorePermit, Semaphore};
use tonic::transport::server::{Connected, TcpConnectInfo};

/// A listener with a cap on open connections.
pub struct CappedListener {
    inner: TcpListener,
    permits: Arc<Semaphore>,
}

/// An accepted connection; its slot frees when it is dropped.
pub struct CappedStream {
    inner: TcpStream,
    // Held for the connection's life: the cap counts it until then.
    _permit: OwnedSemaphorePermit,
}

impl CappedListener {
    /// `inner`, holding at most `cap` connections (at least 1).
    pub fn new(inner: TcpListener, cap: usize) -> Self {
        Self {
            inner,
            permits: Arc::new(Semaphore::new(cap.max(1))),
        }
    }

    /// Waits for a free slot, then for a connection.
    pub async fn accept_capped(&self) -> io::Result<(CappedStream, SocketAddr)> {
        let permit = self
            .permits
            .clone()
            .acquire_owned()
            .await
            .map_err(|_| io::Error::other("connection cap closed"))?;
        let (inner, addr) = self.inner.accept().await?;
        // Small deltas and answers: send them at once.
        let _ = inner.set_nodelay(true);
        Ok((
            CappedStream {
                inner,
                _permit: permit,
            },
            addr,
        ))
    }

    /// The connections as a stream, for tonic's `serve_with_incoming`.
    pub fn incoming(self) -> impl Stream<Item = io::Result<CappedStream>> + Send + 'static {
        futures_util::stream::unfold(self, |l| async move {
            let next = l.accept_capped().await.map(|(s, _)| s);
            Some((next, l))
        })
    }
}

impl axum::serve::Listener for CappedListener {
    type Io = CappedStream;
    type Addr = SocketAddr;

    async fn accept(&mut self) -> (CappedStream, SocketAddr) {
        loop {
            match self.accept_capped().await {
                Ok(c) => return c,
                // As axum's own listener does: a failed accept (out of file
                // descriptors, a reset) is logged and retried after a pause.
                Err(e) => {
                    tracing::warn!("accept: {e}");
                    tokio::time::sleep(std::time::Duration::from_millis(50)).await;
                }
            }
        }
    }

    fn local_addr(&self) -> io::Result<SocketAddr> {
        self.inner.local_addr()
    }
}

impl Connected for CappedStream {
    type ConnectInfo = TcpConnectInfo;

    fn connect_info(&self) -> TcpConnectInfo {
        self.inner.connect_info()
    }
}

impl AsyncRead for CappedStream {
    fn poll_read(
        mut self: Pin<&mut Self>,
        cx: &mut Context<'_>,
        buf: &mut ReadBuf<'_>,
    ) -> Poll<io::Result<()>> {
        Pin::new(&mut self.inner).poll_read(cx, buf)
    }
}

impl AsyncWrite for CappedStream {
    fn poll_write(
        mut self: Pin<&mut Self>,
        cx: &mut Context<'_>,
        buf: &[u8],
    ) -> Poll<io::Result<usize>> {
        Pin::new(&mut self.inner).poll_write(cx, buf)
    }

    fn poll_flush(mut self: Pin<&mut Self>, cx: &mut Context<'_>) -> Poll<io::Result<()>> {
        Pin::new(&mut self.inner).poll_flush(cx)
    }

    fn poll_shutdown(mut self: Pin<&mut Self>, cx: &mut Context<'_>) -> Poll<io::Result<()>> {
        Pin::new(&mut self.inner).poll_shutdown(cx)
    }

    fn poll_write_vectored(
        mut self: Pin<&mut Self>,
        cx: &mut Context<'_>,
        bufs: &[io::IoSlice<'_>],
    ) -> Poll<io::Result<usize>> {
        Pin::new(&mut self.inner).poll_write_vectored(cx, bufs)
    }

    fn is_write_vectored(&self) -> bool {
        self.inner.is_write_vectored()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[tokio::test]
    async fn a_connection_past_the_cap_waits_for_a_slot() {
        let tcp = TcpListener::bind("127.0.0.1:0").await.unwrap();
        let addr = tcp.local_addr().unwrap();
        let listener = Arc::new(CappedListener::new(tcp, 1));
        let _a = TcpStream::connect(addr).await.unwrap();
        let (first, _) = listener.accept_capped().await.unwrap();
        let _b = TcpStream::connect(addr).await.unwrap();
        let l = listener.clone();
        let second = tokio::spawn(async move { l.accept_capped().await.map(|_| ()) });
        tokio::time::sleep(std::time::Duration::from_millis(100)).await;
        assert!(!second.is_finished(), "accepted past the cap");
        drop(first);
        tokio::time::timeout(std::time::Duration::from_secs(5), second)
            .await
            .expect("accepted once a slot freed")
            .unwrap()
            .unwrap();
    }
}
