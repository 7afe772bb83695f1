//! The typed ports of the IPC layer, [`Publisher`], [`Subscriber`], [`Notifier`] and
//! [`Listener`], and the one quality of service every port is opened with (see the `ipc` module's
//! documentation): what makes any two processes of this workspace agree on a service.

use core::marker::PhantomData;
use core::time::Duration;
use std::sync::Arc;

use iceoryx2::port::listener::Listener as IoxListener;
use iceoryx2::port::notifier::Notifier as IoxNotifier;
use iceoryx2::port::publisher::Publisher as IoxPublisher;
use iceoryx2::port::subscriber::Subscriber as IoxSubscriber;
use iceoryx2::prelude::*;
use iceoryx2::service::builder::publish_subscribe::PublishSubscribeOpenOrCreateError;

use super::{Ipc, IpcError};
use crate::{Message, monotonic_ns};

/// The number of samples each subscriber buffers before the oldest is overwritten.
pub const SUBSCRIBER_BUFFER: usize = 4;
const MAX_PUBLISHERS: usize = 4;
const MAX_SUBSCRIBERS: usize = 8;
const MAX_NODES: usize = 16;
/// The largest event id of our event services. Every notify uses the default id 0; iceoryx2
/// keeps one bit per possible id and a listener's every wake-up clears them one byte at a
/// time, so 255 possible ids (its default) cost 32 atomic swaps and 256 bit tests per wake-up
/// where 8 cost one.
const EVENT_ID_MAX: usize = 7;
const MAX_NOTIFIERS: usize = 8;
const MAX_LISTENERS: usize = 8;

/// The ports of an open instance.
impl Ipc {
    /// A publisher of `T` on `service` (a name from [`Ipc::names`]).
    pub fn publisher<T: Message>(&self, service: &str) -> Result<Publisher<T>, IpcError> {
        let service_name: Arc<str> = service.into();
        let factory = self.pubsub::<T>(&service_name)?;
        let publisher = factory
            .publisher_builder()
            .max_loaned_samples(1)
            .create()
            .map_err(|e| port_error(&service_name, "publisher", e))?;
        self.share()?;
        let notifier = self.notifier(service)?;
        Ok(Publisher {
            service: service_name,
            publisher,
            notifier,
            seq: 0,
        })
    }

    /// A subscriber of `T` on `service` (a name from [`Ipc::names`]).
    pub fn subscriber<T: Message>(&self, service: &str) -> Result<Subscriber<T>, IpcError> {
        let service_name: Arc<str> = service.into();
        let factory = self.pubsub::<T>(&service_name)?;
        let subscriber = factory
            .subscriber_builder()
            .buffer_size(SUBSCRIBER_BUFFER)
            .create()
            .map_err(|e| port_error(&service_name, "subscriber", e))?;
        self.share()?;
        let listener = self.listener(service)?;
        Ok(Subscriber {
            service: service_name,
            subscriber,
            listener,
            refused: 0,
            _marker: PhantomData,
        })
    }

    /// A notifier on the event service `service`.
    pub fn notifier(&self, service: &str) -> Result<Notifier, IpcError> {
        let service_name: Arc<str> = service.into();
        let factory = self.event(&service_name)?;
        let notifier = factory
            .notifier_builder()
            .create()
            .map_err(|e| port_error(&service_name, "notifier", e))?;
        self.share()?;
        Ok(Notifier {
            service: service_name,
            notifier,
        })
    }

    /// A listener on the event service `service`.
    pub fn listener(&self, service: &str) -> Result<Listener, IpcError> {
        let service_name: Arc<str> = service.into();
        let factory = self.event(&service_name)?;
        let listener = factory
            .listener_builder()
            .create()
            .map_err(|e| port_error(&service_name, "listener", e))?;
        if self.sharing.is_some() {
            self.share()?;
            // A notifier that tried this listener before it was handed over gave up on it and
            // retries only when the service's listeners change: add one and take it away.
            // (iceoryx2 0.10, port/notifier.rs: ListenerConnections::create ignores a listener it
            // may not open; update_connections repopulates only on a changed listener list.)
            drop(
                factory
                    .listener_builder()
                    .create()
                    .map_err(|e| port_error(&service_name, "listener", e))?,
            );
        }
        Ok(Listener {
            service: service_name,
            listener,
        })
    }

    /// The publish-subscribe service `service` of `T`, opened or created with the quality of
    /// service every port of this workspace uses.
    fn pubsub<T: Message>(
        &self,
        service: &Arc<str>,
    ) -> Result<
        iceoryx2::service::port_factory::publish_subscribe::PortFactory<ipc::Service, T, ()>,
        IpcError,
    > {
        let name = service_name(service)?;
        self.node
            .service_builder(&name)
            .publish_subscribe::<T>()
            .history_size(0)
            .subscriber_max_buffer_size(SUBSCRIBER_BUFFER)
            .subscriber_max_borrowed_samples(1)
            .enable_safe_overflow(true)
            .max_publishers(MAX_PUBLISHERS)
            .max_subscribers(MAX_SUBSCRIBERS)
            .max_nodes(MAX_NODES)
            .open_or_create()
            .map_err(|e| match e {
                PublishSubscribeOpenOrCreateError::PublishSubscribeOpenError(
                    iceoryx2::service::builder::publish_subscribe::PublishSubscribeOpenError::IncompatibleTypes,
                ) => IpcError::IncompatibleLayout {
                    service: service.clone(),
                    // SAFETY: the type name is a static string set by the derive macro.
                    type_name: unsafe { <T as ZeroCopySend>::type_name() },
                },
                other => IpcError::Service {
                    service: service.clone(),
                    reason: format!("{other:?}"),
                },
            })
    }

    /// The event service `service`, opened or created with the quality of service every port of
    /// this workspace uses.
    fn event(
        &self,
        service: &Arc<str>,
    ) -> Result<iceoryx2::service::port_factory::event::PortFactory<ipc::Service>, IpcError> {
        let name = service_name(service)?;
        self.node
            .service_builder(&name)
            .event()
            .event_id_max_value(EVENT_ID_MAX)
            .max_notifiers(MAX_NOTIFIERS)
            .max_listeners(MAX_LISTENERS)
            .max_nodes(MAX_NODES)
            .open_or_create()
            .map_err(|e| IpcError::Service {
                service: service.clone(),
                reason: format!("{e:?}"),
            })
    }
}

/// Typed publisher of one service. Stamps every sample with its sequence number and the
/// monotonic time, and wakes the service's listeners.
pub struct Publisher<T: Message> {
    service: Arc<str>,
    publisher: IoxPublisher<ipc::Service, T, ()>,
    notifier: Notifier,
    seq: u64,
}

impl<T: Message> Publisher<T> {
    /// Sends `msg` with `header.seq` set to this publisher's next sequence number (the first
    /// sample gets 1) and `header.stamp_ns` set to the current monotonic time. Returns the
    /// sequence number.
    /// Copies the message into a loaned shared-memory sample (one 48-byte heap allocation
    /// inside iceoryx2) and wakes the listeners.
    ///
    /// Refuses (and does not count) a message that fails [`Message::validate`].
    pub fn send(&mut self, msg: &T) -> Result<u64, IpcError> {
        let mut sample = *msg;
        let header = sample.header_mut();
        header.seq = self.seq + 1;
        header.stamp_ns = monotonic_ns();
        self.send_unstamped(&sample)?;
        self.seq += 1;
        Ok(self.seq)
    }

    /// Sends `msg` with its header as given (for replay and tests). Refuses a message that fails
    /// [`Message::validate`].
    pub fn send_unstamped(&mut self, msg: &T) -> Result<(), IpcError> {
        msg.validate().map_err(|source| IpcError::Invalid {
            service: self.service.clone(),
            source,
        })?;
        let transfer = |operation, e: &dyn core::fmt::Debug| IpcError::Transfer {
            service: self.service.clone(),
            operation,
            reason: format!("{e:?}"),
        };
        let sample = self
            .publisher
            .loan_uninit()
            .map_err(|e| transfer("loan", &e))?;
        sample
            .write_payload(*msg)
            .send()
            .map_err(|e| transfer("send", &e))?;
        self.notifier.notify()
    }

    /// The sequence number of the last sample sent (0 before the first).
    pub fn last_seq(&self) -> u64 {
        self.seq
    }

    /// The service name.
    pub fn service(&self) -> &str {
        &self.service
    }
}

/// Typed subscriber of one service. Hands out validated copies.
pub struct Subscriber<T: Message> {
    service: Arc<str>,
    subscriber: IoxSubscriber<ipc::Service, T, ()>,
    listener: Listener,
    refused: u64,
    _marker: PhantomData<T>,
}

impl<T: Message> Subscriber<T> {
    /// The oldest buffered sample, if any. A sample that fails [`Message::validate`] is consumed,
    /// counted in [`Subscriber::refused`] and returned as [`IpcError::Invalid`].
    pub fn recv(&mut self) -> Result<Option<T>, IpcError> {
        let sample = self.subscriber.receive().map_err(|e| IpcError::Transfer {
            service: self.service.clone(),
            operation: "receive",
            reason: format!("{e:?}"),
        })?;
        let Some(sample) = sample else {
            return Ok(None);
        };
        let value = *sample.payload();
        drop(sample);
        match value.validate() {
            Ok(()) => Ok(Some(value)),
            Err(source) => {
                self.refused += 1;
                Err(IpcError::Invalid {
                    service: self.service.clone(),
                    source,
                })
            }
        }
    }

    /// Consumes every buffered sample and returns the newest valid one. Invalid samples are
    /// counted in [`Subscriber::refused`]; if the newest sample is invalid its error is returned.
    pub fn drain_latest(&mut self) -> Result<Option<T>, IpcError> {
        let mut latest = None;
        loop {
            match self.recv() {
                Ok(Some(v)) => latest = Some(v),
                Ok(None) => return Ok(latest),
                Err(IpcError::Invalid { service, source }) => {
                    if !self.subscriber.has_samples().unwrap_or(false) {
                        return Err(IpcError::Invalid { service, source });
                    }
                }
                Err(e) => return Err(e),
            }
        }
    }

    /// Returns the oldest buffered sample, or blocks up to `timeout` for one to arrive.
    /// `Ok(None)` means the timeout passed without a sample.
    pub fn wait(&mut self, timeout: Duration) -> Result<Option<T>, IpcError> {
        if let Some(v) = self.recv()? {
            return Ok(Some(v));
        }
        let deadline = std::time::Instant::now() + timeout;
        loop {
            let now = std::time::Instant::now();
            if now >= deadline {
                return Ok(None);
            }
            self.listener.wait(deadline - now)?;
            if let Some(v) = self.recv()? {
                return Ok(Some(v));
            }
        }
    }

    /// Samples refused by validation since this subscriber was created.
    pub fn refused(&self) -> u64 {
        self.refused
    }

    /// The service name.
    pub fn service(&self) -> &str {
        &self.service
    }
}

/// Wakes the listeners of one event service.
pub struct Notifier {
    service: Arc<str>,
    notifier: IoxNotifier<ipc::Service>,
}

impl Notifier {
    /// Wakes every listener of the service.
    pub fn notify(&self) -> Result<(), IpcError> {
        self.notifier
            .notify()
            .map(|_| ())
            .map_err(|e| IpcError::Transfer {
                service: self.service.clone(),
                operation: "notify",
                reason: format!("{e:?}"),
            })
    }
}

/// The shortest wait handed to iceoryx2 (see [`Listener::wait`]).
const MIN_WAIT: Duration = Duration::from_micros(1);

/// Blocks until an event service is notified.
pub struct Listener {
    service: Arc<str>,
    listener: IoxListener<ipc::Service>,
}

impl Listener {
    /// Blocks until a notification arrives or `timeout` passes, then consumes every pending
    /// notification. Returns whether a notification arrived.
    pub fn wait(&self, timeout: Duration) -> Result<bool, IpcError> {
        let mut woke = false;
        // iceoryx2 hands the timeout to the socket in whole microseconds, and a zero there
        // means no timeout at all: a wait shorter than 1 us would block until the next
        // notification, however late. It waits at least 1 us instead.
        self.listener
            .timed_wait(|_| woke = true, timeout.max(MIN_WAIT))
            .map_err(|e| IpcError::Transfer {
                service: self.service.clone(),
                operation: "wait",
                reason: format!("{e:?}"),
            })?;
        Ok(woke)
    }
}

fn service_name(service: &Arc<str>) -> Result<ServiceName, IpcError> {
    ServiceName::new(service).map_err(|e| IpcError::InvalidName {
        name: service.to_string(),
        reason: format!("{e:?}"),
    })
}

fn port_error(service: &Arc<str>, port: &'static str, e: impl core::fmt::Debug) -> IpcError {
    IpcError::Port {
        service: service.clone(),
        port,
        reason: format!("{e:?}"),
    }
}
