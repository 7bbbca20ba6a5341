//! A cap on the connections the learner's gRPC ingest holds at once: each accepted TCP
//! connection takes a slot for as long as it is open, and one that finds every slot taken is
//! closed as it is accepted, before it can send a byte that the server would buffer. With the
//! HTTP/2 flow-control windows (per stream and per connection) this bounds the bytes that
//! clients can make the learner hold, whoever they are.

use std::io;
use std::pin::Pin;
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::task::{Context, Poll};
use tokio::io::{AsyncRead, AsyncWrite, ReadBuf};
use tokio::net::TcpStream;
use tokio::sync::{OwnedSemaphorePermit, Semaphore};
use tokio_stream::{Stream, StreamExt};
use tonic::transport::server::{Connected, TcpConnectInfo, TcpIncoming};

/// An accepted connection holding one of the cap's slots until it is dropped.
#[derive(Debug)]
pub struct CappedConnection {
    inner: TcpStream,
    _slot: OwnedSemaphorePermit,
}

/// The connections of `incoming`, at most `max` open at once; the others are closed as they
/// are accepted and counted in `refused`.
pub fn capped(
    incoming: TcpIncoming,
    max: usize,
    refused: Arc<AtomicU64>,
) -> impl Stream<Item = io::Result<CappedConnection>> {
    let slots = Arc::new(Semaphore::new(max));
    incoming.filter_map(move |accepted| match accepted {
        Ok(inner) => match slots.clone().try_acquire_owned() {
            Ok(slot) => Some(Ok(CappedConnection { inner, _slot: slot })),
            Err(_) => {
                let total = refused.fetch_add(1, Ordering::Relaxed) + 1;
                // One line per power of two: a flood of connections cannot flood the log.
                if total.is_power_of_two() {
                    tracing::warn!(
                        peer = ?inner.peer_addr().ok(),
                        max_connections = max,
                        refused_connections = total,
                        "grpc ingest connection closed: the ingest holds its most connections"
                    );
                }
                None
            }
        },
        Err(e) => Some(Err(e)),
    })
}

impl Connected for CappedConnection {
    type ConnectInfo = TcpConnectInfo;

    fn connect_info(&self) -> Self::ConnectInfo {
        self.inner.connect_info()
    }
}

impl AsyncRead for CappedConnection {
    fn poll_read(
        self: Pin<&mut Self>,
        cx: &mut Context<'_>,
        buf: &mut ReadBuf<'_>,
    ) -> Poll<io::Result<()>> {
        Pin::new(&mut self.get_mut().inner).poll_read(cx, buf)
    }
}

impl AsyncWrite for CappedConnection {
    fn poll_write(
        self: Pin<&mut Self>,
        cx: &mut Context<'_>,
        buf: &[u8],
    ) -> Poll<io::Result<usize>> {
        Pin::new(&mut self.get_mut().inner).poll_write(cx, buf)
    }

    fn poll_write_vectored(
        self: Pin<&mut Self>,
        cx: &mut Context<'_>,
        bufs: &[io::IoSlice<'_>],
    ) -> Poll<io::Result<usize>> {
        Pin::new(&mut self.get_mut().inner).poll_write_vectored(cx, bufs)
    }

    fn is_write_vectored(&self) -> bool {
        self.inner.is_write_vectored()
    }

    fn poll_flush(self: Pin<&mut Self>, cx: &mut Context<'_>) -> Poll<io::Result<()>> {
        Pin::new(&mut self.get_mut().inner).poll_flush(cx)
    }

    fn poll_shutdown(self: Pin<&mut Self>, cx: &mut Context<'_>) -> Poll<io::Result<()>> {
        Pin::new(&mut self.get_mut().inner).poll_shutdown(cx)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use tokio::io::AsyncReadExt;

    /// Connections beyond the cap are closed at once (the client reads end of file) and
    /// counted; a closed one frees its slot for the next.
    #[tokio::test]
    async fn connections_beyond_the_cap_are_closed_and_counted_and_slots_come_back() {
        let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
        let addr = listener.local_addr().unwrap();
        let refused = Arc::new(AtomicU64::new(0));
        let mut incoming = Box::pin(capped(TcpIncoming::from(listener), 2, refused.clone()));
        let mut clients = Vec::new();
        let mut held = Vec::new();
        for _ in 0..2 {
            clients.push(TcpStream::connect(addr).await.unwrap());
            held.push(incoming.next().await.unwrap().unwrap());
        }
        // With both slots held, the third is accepted and closed inside the stream: the
        // stream yields nothing for it, and its client reads end of file.
        let mut third = TcpStream::connect(addr).await.unwrap();
        let mut byte = [0u8; 1];
        tokio::select! {
            _ = incoming.next() => panic!("a connection beyond the cap came through"),
            read = third.read(&mut byte) => assert_eq!(read.unwrap(), 0, "closed at once"),
        }
        // A closed connection frees its slot for the next.
        held.pop();
        let fourth = TcpStream::connect(addr).await.unwrap();
        let next = incoming.next().await.unwrap().unwrap();
        assert_eq!(
            next.connect_info().remote_addr(),
            Some(fourth.local_addr().unwrap())
        );
        assert_eq!(refused.load(Ordering::Relaxed), 1);
    }
}
