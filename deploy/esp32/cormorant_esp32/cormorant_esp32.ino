// Cormorant ESP32 firmware, reference sketch of the line protocol version 1 (docs/hardware.md).
//
// Pressure array (4 piezoresistive sensors through instrumentation amplifiers on ADC1) sampled
// at 200 Hz, clamp stepper (STEP/DIR/EN) on a bidirectional ball screw with two limit switches,
// host watchdog. The Python emulator (cormorant.drivers.esp32_emulator) implements the same
// behaviour and is what the tests run against; this sketch is the reference for the board.
// Arduino-ESP32 core 2.x or 3.x; no libraries beyond the core.
//
// Pins and mechanics below are the ones of docs/hardware.md; calibrate STEPS_PER_MM_GAP, the
// force gains and offsets for your build (kept in NVS by a production firmware).

#include <Arduino.h>

// ---- pins ------------------------------------------------------------------------------------
static const int PIN_ADC[4] = {36, 39, 34, 35};  // FL, FR, RL, RR (ADC1 only)
static const int PIN_STEP = 25, PIN_DIR = 26, PIN_EN = 27, PIN_DIAG = 14;
static const int PIN_LIMIT_OPEN = 32, PIN_LIMIT_CLOSED = 33, PIN_ESTOP = 13;

// ---- mechanism ---------------------------------------------------------------------------------
static const float GAP_OPEN_MM = 360.0f, GAP_MIN_MM = 50.0f;
static const float SPEED_MAX_MM_S = 80.0f;
static const float STEPS_PER_MM_GAP = 400.0f;  // 200 steps x 16 microsteps / 4 mm lead, / 2 (both jaws)
static const float STALL_LOAD_N = 60.0f;
static const float LOAD_N_PER_COUNT = 0.01f;  // jaw load cell (or StallGuard) scale: calibrate

// ---- pressure calibration (newtons = gain * (counts - offset)) --------------------------------
static float gainN[4] = {0.005f, 0.005f, 0.005f, 0.005f};
static float offsetCounts[4] = {124, 124, 124, 124};

// ---- protocol state ---------------------------------------------------------------------------
static const char *FIRMWARE = "cormorant-esp32-1.0";
static uint32_t pseq = 0, cseq = 0;
static uint32_t watchdogMs = 500, lastHostMs = 0;
static bool heardHost = false;

// ---- clamp state (shared with the step timer) -----------------------------------------------------
static volatile int32_t posSteps = 0;      // gap in steps from GAP_MIN
static volatile int32_t targetSteps = 0;
static volatile bool moving = false;
static volatile int8_t dirSign = 0;        // +1 opening, -1 closing
static float rateMmS = 0.0f, maxLoadN = 40.0f;
static bool hasTarget = false;
static const char *fault = nullptr;        // latched: "stall" "limit" "watchdog" "estop"
static hw_timer_t *stepTimer = nullptr, *sampleTimer = nullptr;
static volatile bool sampleDue = false;

static float gapMm() { return GAP_MIN_MM + posSteps / STEPS_PER_MM_GAP; }
static float loadN() { return analogRead(PIN_DIAG) * LOAD_N_PER_COUNT; }  // replace with your load cell
static bool limitOpen() { return digitalRead(PIN_LIMIT_OPEN) == HIGH; }   // NC to GND: HIGH = pressed/broken
static bool limitClosed() { return digitalRead(PIN_LIMIT_CLOSED) == HIGH; }

// ---- framing ----------------------------------------------------------------------------------------
static void sendSentence(const char *body) {
  uint8_t cs = 0;
  for (const char *p = body; *p; ++p) cs ^= (uint8_t)*p;
  char line[180];
  snprintf(line, sizeof line, "$%s*%02X\n", body, cs);
  Serial.write((const uint8_t *)line, strlen(line));
}

static void ack(const char *id, bool ok, const char *reason) {
  char b[120];
  snprintf(b, sizeof b, "A,%s,%s,%s", id, ok ? "OK" : "ERR", reason && *reason ? reason : "-");
  sendSentence(b);
}

static void raiseFault(const char *kind, const char *detail) {
  fault = kind;
  moving = false;
  char b[80];
  snprintf(b, sizeof b, "F,%s,%s", kind, detail && *detail ? detail : "-");
  sendSentence(b);
}

static void sendStatus() {
  uint8_t flags = 8;  // stepper enabled
  if (moving) flags |= 1;
  if (limitOpen()) flags |= 2;
  if (limitClosed()) flags |= 4;
  char target[16];
  if (hasTarget) snprintf(target, sizeof target, "%.2f", GAP_MIN_MM + targetSteps / STEPS_PER_MM_GAP);
  else strcpy(target, "-");
  float speed = moving ? dirSign * rateMmS : 0.0f;
  char b[160];
  snprintf(b, sizeof b, "C,%lu,%lu,%.2f,%s,%.2f,%.2f,%X,%s", (unsigned long)cseq++,
           (unsigned long)millis(), gapMm(), target, speed, loadN(), flags, fault ? fault : "-");
  sendSentence(b);
}

// ---- stepper: one STEP pulse per timer interrupt -----------------------------------------------------
void IRAM_ATTR onStep() {
  if (!moving) return;
  if (posSteps == targetSteps) { moving = false; return; }
  digitalWrite(PIN_STEP, HIGH);
  posSteps += dirSign;
  digitalWrite(PIN_STEP, LOW);
}

void IRAM_ATTR onSample() { sampleDue = true; }

static void startMove(float targetMm, float speedMmS, float maxLoad) {
  targetSteps = (int32_t)((targetMm - GAP_MIN_MM) * STEPS_PER_MM_GAP);
  rateMmS = min(speedMmS, SPEED_MAX_MM_S);
  maxLoadN = maxLoad;
  hasTarget = true;
  dirSign = targetSteps > posSteps ? 1 : -1;
  digitalWrite(PIN_DIR, dirSign > 0 ? HIGH : LOW);
  uint64_t periodUs = (uint64_t)(1e6f / (rateMmS * STEPS_PER_MM_GAP));
  timerAlarm(stepTimer, periodUs, true, 0);  // core 3.x API; on 2.x: timerAlarmWrite + Enable
  moving = targetSteps != posSteps;
}

// ---- commands ----------------------------------------------------------------------------------------
static void handle(char *body) {
  char *fields[8];
  int n = 0;
  for (char *tok = strtok(body, ","); tok && n < 8; tok = strtok(nullptr, ",")) fields[n++] = tok;
  if (n == 0) return;
  lastHostMs = millis();
  heardHost = true;
  const char *type = fields[0];
  const char *id = n > 1 ? fields[1] : "0";
  if (!strcmp(type, "K")) return;
  if (!strcmp(type, "M")) {
    if (n != 5) return ack(id, false, "bad fields");
    float target = atof(fields[2]), speed = atof(fields[3]), load = atof(fields[4]);
    if (fault) { char r[32]; snprintf(r, sizeof r, "fault %s", fault); return ack(id, false, r); }
    if (target < GAP_MIN_MM - 0.01f || target > GAP_OPEN_MM + 0.01f) return ack(id, false, "target out of range");
    if (speed <= 0 || load <= 0) return ack(id, false, "speed and load must be > 0");
    startMove(target, speed, load);
    ack(id, true, nullptr);
  } else if (!strcmp(type, "O")) {
    float speed = n > 2 ? atof(fields[2]) : 40.0f;
    if (speed <= 0) return ack(id, false, "speed must be > 0");
    startMove(GAP_OPEN_MM, speed, 1e6f);
    ack(id, true, nullptr);
  } else if (!strcmp(type, "S")) {
    moving = false;
    ack(id, true, nullptr);
  } else if (!strcmp(type, "R")) {
    fault = nullptr;
    ack(id, true, nullptr);
  } else if (!strcmp(type, "W")) {
    long ms = n > 2 ? atol(fields[2]) : 0;
    if (ms < 100 || ms > 5000) return ack(id, false, "watchdog out of range");
    watchdogMs = ms;
    ack(id, true, nullptr);
  } else if (!strcmp(type, "V")) {
    char b[96];
    snprintf(b, sizeof b, "H,%lu,%s,1,%lu", (unsigned long)millis(), FIRMWARE, (unsigned long)watchdogMs);
    sendSentence(b);
    ack(id, true, nullptr);
  } else {
    return ack(id, false, "unknown command");
  }
  sendStatus();
}

// A line is accepted only when framed and its checksum matches; anything else is dropped.
static void readHost() {
  static char buf[170];
  static size_t len = 0;
  static bool skipping = false;
  while (Serial.available()) {
    char c = (char)Serial.read();
    if (c == '\n') {
      if (!skipping && len > 4 && buf[0] == '$' && buf[len - 3] == '*') {
        buf[len] = 0;
        uint8_t cs = 0;
        for (size_t i = 1; i < len - 3; ++i) cs ^= (uint8_t)buf[i];
        if ((uint8_t)strtol(&buf[len - 2], nullptr, 16) == cs) {
          buf[len - 3] = 0;
          handle(&buf[1]);
        }
      }
      len = 0;
      skipping = false;
    } else if (c != '\r') {
      if (len < sizeof buf - 1) buf[len++] = c;
      else skipping = true;
    }
  }
}

void setup() {
  Serial.setRxBufferSize(1024);
  Serial.begin(921600);
  pinMode(PIN_STEP, OUTPUT);
  pinMode(PIN_DIR, OUTPUT);
  pinMode(PIN_EN, OUTPUT);
  digitalWrite(PIN_EN, HIGH);  // disabled while booting
  pinMode(PIN_LIMIT_OPEN, INPUT_PULLUP);
  pinMode(PIN_LIMIT_CLOSED, INPUT_PULLUP);
  pinMode(PIN_ESTOP, INPUT_PULLUP);
  analogSetAttenuation(ADC_11db);
  stepTimer = timerBegin(1000000);          // 1 MHz tick (core 3.x)
  timerAttachInterrupt(stepTimer, &onStep);
  sampleTimer = timerBegin(1000000);
  timerAttachInterrupt(sampleTimer, &onSample);
  timerAlarm(sampleTimer, 5000, true, 0);   // 200 Hz
  digitalWrite(PIN_EN, LOW);
  // homing: open until the open limit switch, which defines GAP_OPEN
  posSteps = 0;
  targetSteps = 1 << 30;
  dirSign = 1;
  digitalWrite(PIN_DIR, HIGH);
  rateMmS = 20.0f;
  timerAlarm(stepTimer, (uint64_t)(1e6f / (rateMmS * STEPS_PER_MM_GAP)), true, 0);
  moving = true;
  uint32_t t0 = millis();
  while (!limitOpen() && millis() - t0 < 30000) delay(1);
  moving = false;
  posSteps = (int32_t)((GAP_OPEN_MM - GAP_MIN_MM) * STEPS_PER_MM_GAP);
  if (!limitOpen()) raiseFault("limit", "homing");
  char b[96];
  snprintf(b, sizeof b, "H,%lu,%s,1,%lu", (unsigned long)millis(), FIRMWARE, (unsigned long)watchdogMs);
  sendSentence(b);
}

void loop() {
  static uint32_t nextStatus = 0;
  static bool lastMoving = false;
  readHost();
  uint32_t now = millis();
  if (sampleDue) {
    sampleDue = false;
    float f[4];
    for (int i = 0; i < 4; ++i) {
      uint32_t acc = 0;
      for (int k = 0; k < 8; ++k) acc += analogRead(PIN_ADC[i]);
      f[i] = gainN[i] * (acc / 8.0f - offsetCounts[i]);
    }
    char b[120];
    snprintf(b, sizeof b, "P,%lu,%lu,%.3f,%.3f,%.3f,%.3f", (unsigned long)pseq++,
             (unsigned long)now, f[0], f[1], f[2], f[3]);
    sendSentence(b);
  }
  if (moving) {
    float load = loadN();
    if (dirSign < 0 && load >= STALL_LOAD_N) raiseFault("stall", "load");
    else if (dirSign < 0 && load >= maxLoadN) moving = false;  // holding, not a fault
    else if (dirSign < 0 && limitClosed()) {
      moving = false;
      if (gapMm() > GAP_MIN_MM + 5.0f) raiseFault("limit", "closed switch early");
    } else if (dirSign > 0 && limitOpen()) {
      moving = false;
      posSteps = (int32_t)((GAP_OPEN_MM - GAP_MIN_MM) * STEPS_PER_MM_GAP);  // re-home
      if (fault && (!strcmp(fault, "stall") || !strcmp(fault, "watchdog"))) fault = nullptr;
    }
    if (heardHost && now - lastHostMs > watchdogMs) raiseFault("watchdog", "host silent");
    if (digitalRead(PIN_ESTOP) == HIGH) raiseFault("estop", "loop open");
  }
  if (now >= nextStatus || moving != lastMoving) {
    nextStatus = now + 20;  // 50 Hz
    lastMoving = moving;
    sendStatus();
  }
}
