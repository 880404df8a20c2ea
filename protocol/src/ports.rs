//! A publisher paired with a notifier, and a subscriber paired with a listener.
//!
//! iceoryx2 subscribers cannot sit in a WaitSet themselves, so a send is followed by a
//! notification on the event service of the same name (unless its topic does not
//! [wake](crate::Topic::WAKES)), and a receiver is attached to a WaitSet through its listener.

use std::cell::Cell;

use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::port::update_connections::UpdateConnections;
use iceoryx2::prelude::*;
use iceoryx2::sample::Sample;
use iceoryx2::sample_mut::SampleMut;
use iceoryx2::service::port_factory::publish_subscribe::PortFactory as PubSubFactory;

use crate::topic::Topic;

/// A failure of an iceoryx2 port, with what was being done.
#[derive(Debug, thiserror::Error)]
#[error("{action} on service \"{service}\": {detail}")]
pub struct PortError {
    action: &'static str,
    service: &'static str,
    detail: String,
}

impl PortError {
    pub(crate) fn new(
        action: &'static str,
        service: &'static str,
        e: impl core::fmt::Debug,
    ) -> Self {
        Self {
            action,
            service,
            detail: format!("{e:?}"),
        }
    }
}

/// The service a port belongs to (for its live counts of publishers and subscribers).
pub(crate) type PubSub<T> = PubSubFactory<ipc::Service, T, ()>;

/// Sends samples of `T`, written in place in shared memory, and wakes the receivers.
#[derive(Debug)]
pub struct Sender<T: Topic> {
    publisher: Publisher<ipc::Service, T, ()>,
    notifier: Notifier<ipc::Service>,
    service: PubSub<T>,
    /// Subscribers connected at the last [`Self::update_connections`].
    subscribers: Cell<usize>,
}

impl<T: Topic> Sender<T> {
    pub(crate) fn new(
        publisher: Publisher<ipc::Service, T, ()>,
        notifier: Notifier<ipc::Service>,
        service: PubSub<T>,
    ) -> Self {
        Self {
            publisher,
            notifier,
            service,
            subscribers: Cell::new(0),
        }
    }

    /// Loans a zero-initialised sample to be filled in place.
    pub fn loan(&self) -> Result<SampleMut<ipc::Service, T, ()>, PortError> {
        let mut sample = self
            .publisher
            .loan_uninit()
            .map_err(|e| PortError::new("loan", T::SERVICE, e))?;
        // SAFETY: placement_default initialises every field of the payload in place, after
        // which the payload is a valid `T`.
        Ok(unsafe {
            T::placement_default(sample.payload_mut().as_mut_ptr());
            sample.assume_init()
        })
    }

    /// Publishes a filled sample and, if the topic [wakes](Topic::WAKES), notifies the
    /// listeners.
    pub fn send(&self, sample: SampleMut<ipc::Service, T, ()>) -> Result<(), PortError> {
        sample
            .send()
            .map_err(|e| PortError::new("send", T::SERVICE, e))?;
        if T::WAKES {
            self.notify()?;
        }
        Ok(())
    }

    fn notify(&self) -> Result<(), PortError> {
        self.notifier
            .notify()
            .map(|_| ())
            .map_err(|e| PortError::new("notify", T::SERVICE, e))
    }

    /// Loans, fills with `fill`, sends.
    pub fn send_with(&self, fill: impl FnOnce(&mut T)) -> Result<(), PortError> {
        let mut sample = self.loan()?;
        fill(sample.payload_mut());
        self.send(sample)
    }

    /// Connects subscribers that appeared since the last send, delivering the history to them.
    /// When a service with history gained a subscriber, also notifies, so that the newcomer
    /// (a restarted process) wakes for the sample it was just handed.
    pub fn update_connections(&self) -> Result<(), PortError> {
        self.publisher
            .update_connections()
            .map_err(|e| PortError::new("update connections", T::SERVICE, e))?;
        let now = self.service.dynamic_config().number_of_subscribers();
        if T::WAKES && T::HISTORY > 0 && now > self.subscribers.replace(now) {
            self.notify()?;
        }
        Ok(())
    }
}

/// Wakes the receivers of a wake event of its own ([`crate::Deployment::receiver_woken_by`]).
#[derive(Debug)]
pub struct WakeNotifier {
    notifier: Notifier<ipc::Service>,
    wake: &'static str,
}

impl WakeNotifier {
    pub(crate) fn new(notifier: Notifier<ipc::Service>, wake: &'static str) -> Self {
        Self { notifier, wake }
    }

    /// Wakes every receiver listening on this event.
    pub fn notify(&self) -> Result<(), PortError> {
        self.notifier
            .notify()
            .map(|_| ())
            .map_err(|e| PortError::new("notify", self.wake, e))
    }
}

/// Receives samples of `T`; attach it to a WaitSet to sleep until a sender notifies.
#[derive(Debug)]
pub struct Receiver<T: Topic> {
    subscriber: Subscriber<ipc::Service, T, ()>,
    listener: Listener<ipc::Service>,
    service: PubSub<T>,
}

impl<T: Topic> Receiver<T> {
    pub(crate) fn new(
        subscriber: Subscriber<ipc::Service, T, ()>,
        listener: Listener<ipc::Service>,
        service: PubSub<T>,
    ) -> Self {
        Self {
            subscriber,
            listener,
            service,
        }
    }

    /// Publishers connected to the service now (a SIGKILLed one counts until it is reaped).
    pub fn publishers(&self) -> usize {
        self.service.dynamic_config().number_of_publishers()
    }

    /// Consumes pending wake-ups and says whether there was one; call it whenever the WaitSet
    /// reports this receiver, or the WaitSet fires again at once.
    pub fn drain_events(&self) -> Result<bool, PortError> {
        let mut pending = false;
        self.listener
            .try_wait(|_| pending = true)
            .map(|_| pending)
            .map_err(|e| PortError::new("drain events", T::SERVICE, e))
    }

    /// The oldest unread sample, if any.
    pub fn receive(&self) -> Result<Option<Sample<ipc::Service, T, ()>>, PortError> {
        self.subscriber
            .receive()
            .map_err(|e| PortError::new("receive", T::SERVICE, e))
    }

    /// The newest unread sample, dropping older unread ones. It borrows one sample at a time
    /// (an older one is released before the next is taken), so a caller that still holds a
    /// sample of this service stays within iceoryx2's two borrowed samples per subscriber.
    pub fn latest(&self) -> Result<Option<Sample<ipc::Service, T, ()>>, PortError> {
        while let Some(sample) = self.receive()? {
            let newer = self
                .subscriber
                .has_samples()
                .map_err(|e| PortError::new("look for samples", T::SERVICE, e))?;
            if !newer {
                return Ok(Some(sample));
            }
        }
        Ok(None)
    }
}

impl<T: Topic> FileDescriptorBased for Receiver<T> {
    fn file_descriptor(&self) -> &FileDescriptor {
        self.listener.file_descriptor()
    }
}

impl<T: Topic> SynchronousMultiplexing for Receiver<T> {}
