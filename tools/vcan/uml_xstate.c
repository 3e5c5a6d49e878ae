/*
 * LD_PRELOAD shim for Debian's linux.uml (6.1) on hosts with a large XSAVE area.
 *
 * Why: UML saves a user task's FPU state with PTRACE_GETREGSET(NT_X86_XSTATE) into an
 * 832-byte buffer and writes it back with PTRACE_SETREGSET. Host kernels since 5.14 refuse
 * a SETREGSET shorter than the full XSAVE size (EFAULT), and on CPUs with AVX-512/AMX that
 * size is several KiB, so UML dies at its first user process ("ptrace set fp regs failed,
 * errno = 14"). Newer UML kernels size the buffer from CPUID; Debian's does not.
 *
 * What: this shim keeps a full-size shadow buffer per UML buffer address (one per UML
 * thread), fills it on GETREGSET, and on SETREGSET writes UML's part over the shadow and
 * hands the kernel a full-size buffer. The state UML does not know of (AVX-512 upper
 * registers, AMX tiles) is thereby kept per UML thread too. UML calls ptrace from one host
 * thread, so there is no locking.
 */
#define _GNU_SOURCE
#include <dlfcn.h>
#include <elf.h>
#include <stdarg.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>
#include <sys/ptrace.h>
#include <sys/syscall.h>
#include <sys/types.h>
#include <sys/uio.h>
#include <unistd.h>

#define SLOTS 8192

static struct { void *key; unsigned char *buf; } slots[SLOTS];
static size_t full;

static long raw(long req, pid_t pid, void *data)
{
	return syscall(SYS_ptrace, req, pid, (long)NT_X86_XSTATE, data);
}

/* The kernel reports the full regset size when given a buffer larger than it. */
static size_t full_size(pid_t pid)
{
	static unsigned char probe[1 << 16];
	struct iovec io = { probe, sizeof probe };

	if (!full && raw(PTRACE_GETREGSET, pid, &io) == 0)
		full = io.iov_len;
	return full;
}

/* The shadow of one UML buffer; NULL when the table is full. */
static unsigned char *shadow(void *key, int *fresh)
{
	size_t h = ((uintptr_t)key >> 4) % SLOTS;

	for (size_t i = 0; i < SLOTS; i++, h = (h + 1) % SLOTS) {
		if (slots[h].key == key) {
			*fresh = 0;
			return slots[h].buf;
		}
		if (!slots[h].key) {
			slots[h].buf = calloc(1, full);
			if (!slots[h].buf)
				return NULL;
			slots[h].key = key;
			*fresh = 1;
			return slots[h].buf;
		}
	}
	return NULL;
}

static long xstate(long req, pid_t pid, struct iovec *io)
{
	size_t n = full_size(pid);
	int fresh = 1;
	unsigned char *buf, *tmp;
	struct iovec whole;
	long r = 0;

	if (!n || io->iov_len >= n)
		return raw(req, pid, io);
	buf = shadow(io->iov_base, &fresh);
	tmp = buf ? buf : malloc(n);
	if (!tmp)
		return raw(req, pid, io);
	whole.iov_base = tmp;
	whole.iov_len = n;
	if (req == PTRACE_GETREGSET) {
		r = raw(req, pid, &whole);
		if (r == 0)
			memcpy(io->iov_base, tmp, io->iov_len);
	} else {
		if (fresh)
			r = raw(PTRACE_GETREGSET, pid, &whole);
		if (r == 0) {
			memcpy(tmp, io->iov_base, io->iov_len);
			whole.iov_len = n;
			r = raw(req, pid, &whole);
		}
	}
	if (!buf)
		free(tmp);
	return r;
}

long ptrace(enum __ptrace_request req, ...)
{
	static long (*real)(enum __ptrace_request, ...);
	va_list ap;
	pid_t pid;
	void *addr, *data;

	va_start(ap, req);
	pid = va_arg(ap, pid_t);
	addr = va_arg(ap, void *);
	data = va_arg(ap, void *);
	va_end(ap);
	if ((req == PTRACE_GETREGSET || req == PTRACE_SETREGSET) && (long)addr == NT_X86_XSTATE)
		return xstate(req, pid, data);
	if (!real)
		real = (long (*)(enum __ptrace_request, ...))dlsym(RTLD_NEXT, "ptrace");
	return real(req, pid, addr, data);
}
