// ATmega328P register-level HAL (see avr_hal.hpp). The servo edges are set in software, like the
// Arduino Servo library does, so that simavr's pin-change IRQs can measure them; a Timer1 compare
// handler that starts late is then a wrong pulse width. So: a guard interrupt (compare B) masks
// the USART interrupts 20 µs before every edge and the edge handler (compare A) unmasks them, so
// nothing but the 1 kHz tick (which re-enables interrupts at once) can stand in its way; and the
// USART handlers re-enable interrupts as soon as their state is updated. The USART loses nothing
// meanwhile: 20 µs is a quarter of a byte time and the receiver buffers two bytes.
#include "firmware/hal/avr/avr_hal.hpp"

#include <avr/eeprom.h>
#include <avr/interrupt.h>
#include <avr/io.h>
#include <avr/wdt.h>
#include <util/atomic.h>

#include "telearm/link/protocol/protocol_v1.hpp"

#if F_CPU != 16000000UL
#error "timer and baud constants below assume a 16 MHz clock"
#endif

namespace {

constexpr uint8_t kServoChannels = telearm::protocol::kServoCount;
constexpr uint16_t kTicksPerUs = 2;          // Timer1 prescaler 8 at 16 MHz: 0.5 µs per tick
constexpr uint16_t kFrameTicks = 20000 * kTicksPerUs;  // 50 Hz servo frame
constexpr uint16_t kGuardTicks = 20 * kTicksPerUs;     // USART interrupts masked before an edge
constexpr uint8_t kRxSize = 64;   // powers of two: index masking instead of a modulo
constexpr uint8_t kTxSize = 128;  // the largest frame (72 bytes) plus ACKs queued behind it

volatile uint8_t g_rx_buf[kRxSize];
volatile uint8_t g_rx_head = 0;  // written by the ISR
volatile uint8_t g_rx_tail = 0;  // written by the main loop
volatile uint8_t g_tx_buf[kTxSize];
volatile uint8_t g_tx_head = 0;  // main loop
volatile uint8_t g_tx_tail = 0;  // ISR
volatile uint16_t g_overruns = 0;
volatile uint16_t g_framing_errors = 0;
volatile uint32_t g_millis = 0;

volatile uint16_t g_pulse_ticks[kServoChannels] = {3000, 3000, 3000, 3000, 3000, 3000};
// 0xFF while outputs are on, 0x00 while off: ANDed with the prepared pin state so that enabling
// and disabling cost the ISR the same cycles either way.
volatile uint8_t g_output_mask = 0;
uint8_t g_slot = kServoChannels;  // what the next compare starts: channel 0..5, or the gap
uint8_t g_next_portd = 0;         // pin state the next compare writes, prepared in advance
uint8_t g_next_portb = 0;
uint16_t g_next_compare = 0;
uint16_t g_frame_start = 0;
volatile bool g_guard = false;  // between the guard compare and the edge: USART IRQs masked

// PD3, PD5, PD6 (Arduino 3, 5, 6) and PB1, PB2, PB3 (Arduino 9, 10, 11), in servo order.
constexpr uint8_t kPortDMask = _BV(PD3) | _BV(PD5) | _BV(PD6);
constexpr uint8_t kPortBMask = _BV(PB1) | _BV(PB2) | _BV(PB3);
constexpr uint8_t kChannelPortD[kServoChannels] = {_BV(PD3), _BV(PD5), _BV(PD6), 0, 0, 0};
constexpr uint8_t kChannelPortB[kServoChannels] = {0, 0, 0, _BV(PB1), _BV(PB2), _BV(PB3)};

#if defined(TELEARM_FW_LEADER) && TELEARM_FW_LEADER
constexpr uint8_t kAdcChannels = telearm::protocol::kLeaderChannelCount;
constexpr uint8_t kAdmuxAvcc = _BV(REFS0);  // AVcc reference, right-adjusted result
volatile uint16_t g_adc_counts[kAdcChannels] = {};
uint8_t g_adc_channel = 0;  // being converted now
#endif

}  // namespace

// MCUSR must be read and the watchdog disabled before anything else runs: after a watchdog
// reset the WDT stays enabled at its shortest timeout and would reset the chip again during C++
// start-up. .init3 runs before .data/.bss initialisation, hence .noinit for the saved value.
uint8_t g_reset_flags __attribute__((section(".noinit")));
extern "C" void telearm_save_reset_cause() __attribute__((naked, used, section(".init3")));
extern "C" void telearm_save_reset_cause() {
  g_reset_flags = MCUSR;
  MCUSR = 0;
  wdt_disable();
}

// Servo pulse train: the six pulses follow each other (at most 6 x 2.6 ms) inside a 20 ms
// frame. Each compare first writes a pin state prepared by the previous compare — ending one
// channel's pulse and starting the next in the same two port writes — so the rising and the
// falling edge of a pulse are written by the same instruction at the same offset from the
// interrupt: the width is exact to the timer tick (0.5 µs), whatever the handler does after.
// Compares are scheduled from the previous compare time, never from TCNT1, so latency does not
// accumulate. A pulse already running when outputs are disabled is finished, not cut short: a
// runt pulse would command an extreme position.
ISR(TIMER1_COMPA_vect) {
  const uint8_t mask = g_output_mask;
  PORTD = static_cast<uint8_t>((PORTD & ~kPortDMask) | (g_next_portd & mask));
  PORTB = static_cast<uint8_t>((PORTB & ~kPortBMask) | (g_next_portb & mask));
  const uint16_t now = g_next_compare;
  const uint8_t started = g_slot;
  if (started < kServoChannels) {
    if (started == 0) g_frame_start = now;
    g_next_compare = static_cast<uint16_t>(now + g_pulse_ticks[started]);
    g_slot = static_cast<uint8_t>(started + 1);
  } else {
    g_next_compare = static_cast<uint16_t>(g_frame_start + kFrameTicks);
    g_slot = 0;
  }
  // Prepare what the next compare writes: the next channel high, or everything low for the gap.
  const uint8_t next = g_slot;
  g_next_portd = next < kServoChannels ? kChannelPortD[next] : 0;
  g_next_portb = next < kServoChannels ? kChannelPortB[next] : 0;
  OCR1A = g_next_compare;
  OCR1B = static_cast<uint16_t>(g_next_compare - kGuardTicks);
  // The edges are out: give the USART its interrupts back (TX only if there is something to send).
  g_guard = false;
  uint8_t ucsr = static_cast<uint8_t>(UCSR0B | _BV(RXCIE0));
  if (g_tx_head != g_tx_tail) ucsr = static_cast<uint8_t>(ucsr | _BV(UDRIE0));
  UCSR0B = ucsr;
}

// Guard: shortly before each edge, keep the USART handlers from starting (they would delay it).
ISR(TIMER1_COMPB_vect) {
  g_guard = true;
  UCSR0B &= static_cast<uint8_t>(~(_BV(RXCIE0) | _BV(UDRIE0)));
}

ISR(TIMER0_COMPA_vect, ISR_NOBLOCK) { g_millis = g_millis + 1; }

#if defined(TELEARM_FW_LEADER) && TELEARM_FW_LEADER
// Leader: one conversion after another round ADC0..ADC5, each started by the previous one's
// completion, so the main loop never waits for the converter. The result is read before the
// multiplexer moves on (a MUX change takes effect at the next start, so this order is exact);
// interrupts are back on at once so the Timer1 and USART handlers are never held up.
ISR(ADC_vect, ISR_NOBLOCK) {
  const uint16_t counts = ADC;  // ADCL then ADCH, as the datasheet requires
  const uint8_t ch = g_adc_channel;
  g_adc_counts[ch] = counts;
  const uint8_t next = static_cast<uint8_t>(ch + 1 < kAdcChannels ? ch + 1 : 0);
  g_adc_channel = next;
  ADMUX = static_cast<uint8_t>(kAdmuxAvcc | next);
  ADCSRA |= _BV(ADSC);
}
#endif

ISR(USART_RX_vect) {
  const uint8_t status = UCSR0A;  // error flags belong to the byte in UDR0: read them first
  const uint8_t byte = UDR0;
  // Mask only this interrupt and let Timer1 in: servo edges must not wait for the ring update.
  UCSR0B &= static_cast<uint8_t>(~_BV(RXCIE0));
  sei();
  if (status & _BV(FE0)) g_framing_errors = static_cast<uint16_t>(g_framing_errors + 1);
  if (status & _BV(DOR0)) g_overruns = static_cast<uint16_t>(g_overruns + 1);
  const uint8_t next = static_cast<uint8_t>((g_rx_head + 1) & (kRxSize - 1));
  if (next == g_rx_tail) {
    g_overruns = static_cast<uint16_t>(g_overruns + 1);
  } else {
    g_rx_buf[g_rx_head] = byte;
    g_rx_head = next;
  }
  cli();
  if (!g_guard) UCSR0B |= _BV(RXCIE0);  // else the edge handler re-enables it
}

ISR(USART_UDRE_vect) {
  const uint8_t tail = g_tx_tail;
  if (g_tx_head == tail) {
    UCSR0B &= static_cast<uint8_t>(~_BV(UDRIE0));
    return;
  }
  UDR0 = g_tx_buf[tail];
  g_tx_tail = static_cast<uint8_t>((tail + 1) & (kTxSize - 1));
  // All state is updated: let Timer1 in for the epilogue. Should UDRE be set again at once (the
  // byte went straight into an idle shift register) this handler nests once, harmlessly.
  sei();
}

namespace telearm {
namespace fw {

void AvrHal::init() {
  cli();
  // Servo pins: outputs, low.
  PORTD &= static_cast<uint8_t>(~kPortDMask);
  PORTB &= static_cast<uint8_t>(~kPortBMask);
  DDRD |= kPortDMask;
  DDRB |= kPortBMask;

  // USART0: 115200 8N1, double speed (UBRR 16 -> 117647 baud, +2.1 %). U2X before UBRR:
  // simavr derives its byte timing when UBRR is written, and would otherwise simulate half speed.
  UCSR0A = _BV(U2X0);
  UBRR0 = 16;
  UCSR0C = _BV(UCSZ01) | _BV(UCSZ00);
  UCSR0B = _BV(RXEN0) | _BV(TXEN0) | _BV(RXCIE0);

  // Timer0: CTC at 1 kHz (16 MHz / 64 / 250).
  TCCR0A = _BV(WGM01);
  OCR0A = 249;
  TCCR0B = _BV(CS01) | _BV(CS00);
  TIMSK0 = _BV(OCIE0A);

  // Timer1: free-running at 2 MHz, compare A schedules the servo edges.
  TCCR1A = 0;
  TCCR1B = _BV(CS11);
  TCNT1 = 0;
  g_slot = 0;
  g_next_portd = kChannelPortD[0];
  g_next_portb = kChannelPortB[0];
  g_frame_start = 2000;
  g_next_compare = 2000;  // first frame 1 ms after start-up
  OCR1A = g_next_compare;
  OCR1B = static_cast<uint16_t>(g_next_compare - kGuardTicks);
  TIFR1 = _BV(OCF1A) | _BV(OCF1B);
  TIMSK1 = _BV(OCIE1A) | _BV(OCIE1B);

#if defined(TELEARM_FW_LEADER) && TELEARM_FW_LEADER
  // ADC: AVcc reference, 16 MHz / 128 = 125 kHz (within the 50..200 kHz the datasheet asks for
  // full 10-bit resolution), 13 ADC clocks = 104 us a conversion; digital input buffers off on
  // A0..A5 (they would draw current at mid-rail voltages).
  DIDR0 = 0x3F;
  g_adc_channel = 0;
  ADMUX = kAdmuxAvcc;
  ADCSRA = _BV(ADEN) | _BV(ADIE) | _BV(ADPS2) | _BV(ADPS1) | _BV(ADPS0);
  ADCSRA |= _BV(ADSC);  // completes after sei(); the interrupt chains the rest
#endif

  // Last line of defence against a hung main loop; the loop kicks it every iteration and the
  // EEPROM writer between bytes.
  wdt_enable(WDTO_500MS);
  sei();
}

uint32_t AvrHal::millis() {
  uint32_t v;
  ATOMIC_BLOCK(ATOMIC_RESTORESTATE) { v = g_millis; }
  return v;
}

uint16_t AvrHal::micros16() {
  uint16_t ticks;
  // 16-bit timer reads share the TEMP register with the ISR's OCR1A write.
  ATOMIC_BLOCK(ATOMIC_RESTORESTATE) { ticks = TCNT1; }
  return static_cast<uint16_t>(ticks / kTicksPerUs);
}

bool AvrHal::uart_read(uint8_t& byte) {
  const uint8_t tail = g_rx_tail;
  if (tail == g_rx_head) return false;
  byte = g_rx_buf[tail];
  g_rx_tail = static_cast<uint8_t>((tail + 1) & (kRxSize - 1));
  return true;
}

bool AvrHal::uart_write(const uint8_t* data, uint8_t length) {
  const uint8_t used = static_cast<uint8_t>((g_tx_head - g_tx_tail) & (kTxSize - 1));
  if (length > static_cast<uint8_t>(kTxSize - 1 - used)) return false;
  uint8_t head = g_tx_head;
  for (uint8_t i = 0; i < length; ++i) {
    g_tx_buf[head] = data[i];
    head = static_cast<uint8_t>((head + 1) & (kTxSize - 1));
  }
  g_tx_head = head;
  ATOMIC_BLOCK(ATOMIC_RESTORESTATE) {
    if (!g_guard) UCSR0B |= _BV(UDRIE0);  // else the edge handler enables it in a few µs
  }
  return true;
}

uint16_t AvrHal::uart_take_overruns() {
  uint16_t v;
  ATOMIC_BLOCK(ATOMIC_RESTORESTATE) {
    v = g_overruns;
    g_overruns = 0;
  }
  return v;
}

uint16_t AvrHal::uart_take_framing_errors() {
  uint16_t v;
  ATOMIC_BLOCK(ATOMIC_RESTORESTATE) {
    v = g_framing_errors;
    g_framing_errors = 0;
  }
  return v;
}

void AvrHal::servo_write(uint8_t channel, uint16_t pulse_us) {
  if (channel >= kServoChannels) return;
  const uint16_t ticks = static_cast<uint16_t>(pulse_us * kTicksPerUs);
  ATOMIC_BLOCK(ATOMIC_RESTORESTATE) { g_pulse_ticks[channel] = ticks; }
}

void AvrHal::servo_enable(bool on) { g_output_mask = on ? 0xFF : 0x00; }

void AvrHal::eeprom_read(uint16_t address, uint8_t* data, uint8_t length) {
  eeprom_read_block(data, reinterpret_cast<const void*>(address), length);
}

void AvrHal::eeprom_write(uint16_t address, const uint8_t* data, uint8_t length) {
  for (uint8_t i = 0; i < length; ++i) {
    wdt_reset();  // each changed byte takes 3.4 ms
    eeprom_update_byte(reinterpret_cast<uint8_t*>(address + i), data[i]);
  }
}

void AvrHal::watchdog_kick() { wdt_reset(); }

bool AvrHal::reset_was_watchdog() { return (g_reset_flags & _BV(WDRF)) != 0; }

#if defined(TELEARM_FW_LEADER) && TELEARM_FW_LEADER
void AvrHal::adc_read(uint16_t counts[6]) {
  ATOMIC_BLOCK(ATOMIC_RESTORESTATE) {
    for (uint8_t i = 0; i < kAdcChannels; ++i) counts[i] = g_adc_counts[i];
  }
}
#endif

}  // namespace fw
}  // namespace telearm
